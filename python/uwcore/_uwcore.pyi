"""Type stubs for the native module `uwcore._uwcore`."""

from os import PathLike
from typing import Any, Optional, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

# --- errors -------------------------------------------------------------------------------------

class UwError(Exception): ...
class InvalidParameterError(UwError): ...
class FormatError(UwError): ...
class MismatchError(UwError): ...
class NumericalError(UwError): ...

# --- cameras and rigs ---------------------------------------------------------------------------

class PinholeCamera:
    """Central camera: pinhole intrinsics plus OpenCV distortion (k1, k2, p1, p2, k3)."""

    def __init__(
        self,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        distortion: list[float] | None = None,
    ) -> None: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def fx(self) -> float: ...
    @property
    def fy(self) -> float: ...
    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def distortion(self) -> list[float]: ...
    def k_matrix(self) -> npt.NDArray[np.float64]: ...
    def project(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(N, 3) camera-frame points -> (N, 2) pixels; NaN rows for points behind the camera."""
    def backproject(self, pixels: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(N, 2) pixels -> (N, 3) unit ray directions."""

class StereoCalibration:
    @property
    def depth_m(self) -> float | None: ...
    @property
    def left(self) -> PinholeCamera: ...
    @property
    def right(self) -> PinholeCamera: ...
    @property
    def left_from_right(self) -> npt.NDArray[np.float64]:
        """4x4 transform mapping right-camera points into the left camera frame."""
    @property
    def baseline_m(self) -> float: ...
    @property
    def rms_px(self) -> float | None: ...

class Rig:
    @staticmethod
    def load(path: str | PathLike[str]) -> Rig: ...
    @staticmethod
    def from_json(text: str) -> Rig: ...
    def to_json(self) -> str: ...
    def save(self, path: str | PathLike[str]) -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def calibration_depths_m(self) -> list[float | None]: ...
    @property
    def has_physical(self) -> bool: ...
    def calibration_for_depth(self, depth_m: float) -> StereoCalibration: ...

# --- stereo matching ----------------------------------------------------------------------------

def sgm(
    left: npt.NDArray[np.uint8],
    right: npt.NDArray[np.uint8],
    num_disparities: int = 128,
    min_disparity: int = 0,
    p1: int = 7,
    p2: int = 100,
    eight_paths: bool = True,
    uniqueness: float = 0.03,
    lr_max_diff: float = 1.0,
    speckle_size: int = 100,
    mask: npt.NDArray[np.uint8] | None = None,
    bounds_lo: npt.NDArray[np.float32] | None = None,
    bounds_hi: npt.NDArray[np.float32] | None = None,
    five_paths: bool = False,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Census + semi-global matching on a rectified grey pair -> (disparity, confidence); inf = invalid.

    bounds_lo/bounds_hi (float32, image size, both or neither): per-pixel disparity interval
    [lo, hi]; the search shrinks to their union inside the mask and no pixel leaves its own.
    five_paths: one downward sweep over 5 directions (OpenCV's MODE_SGBM set), overrides eight_paths."""

def disparity_bounds_from_masks(
    left_mask: npt.NDArray[np.uint8],
    right_mask: npt.NDArray[np.uint8] | None = None,
    lo: float = 0.0,
    hi: float = 127.0,
    margin_px: float = 2.0,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Per-pixel (lo, hi) disparity bounds from rectified target masks (right mask row extents)."""

# --- semi-dense matching (h/semidense: uw_core::stereo::semidense) -----------------------------

def semi_dense(
    left: npt.NDArray[np.uint8],
    right: npt.NDArray[np.uint8],
    min_disparity: int = 0,
    num_disparities: int = 128,
    mask: npt.NDArray[np.uint8] | None = None,
    support_step: int = 5,
    support_ratio: float = 0.85,
    min_texture: float = 2.0,
    grid_size: int = 20,
    plane_radius: int = 2,
    prior_sigma: float = 1.0,
    prior_gamma: float = 3.0,
    prior_beta: float = 0.04,
    lr_max_diff: float = 1.0,
    uniqueness: float = 0.0,
    speckle_size: int = 100,
    speckle_range: float = 1.0,
    gap_width: int = 3,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """ELAS-like semi-dense matching on a rectified grey pair -> (disparity, confidence); inf = invalid.

    Support points on a `support_step` grid, a Delaunay plane prior, and a dense search near it.
    Pixels with a mean horizontal gradient below `min_texture` grey levels stay invalid."""

# --- end semi-dense matching ---------------------------------------------------------------------

# --- refraction (flat ports, built-in rigs, depth-dependent calibration analysis) ---------------

class FlatPort:
    """Planar port in the camera frame: air gap, glass slab, water (metres, refractive indices)."""

    def __init__(
        self,
        lens_to_glass_m: float,
        glass_thickness_m: float,
        n_glass: float,
        n_water: float,
        n_air: float = 1.000277,
        normal: tuple[float, float, float] | list[float] = (0.0, 0.0, 1.0),
    ) -> None: ...
    @property
    def lens_to_glass_m(self) -> float: ...
    @property
    def glass_thickness_m(self) -> float: ...
    @property
    def n_air(self) -> float: ...
    @property
    def n_glass(self) -> float: ...
    @property
    def n_water(self) -> float: ...
    @property
    def normal(self) -> list[float]: ...

class Housing:
    """Camera (or projector) behind an optional flat port; exact refractive projection."""

    def __init__(self, camera: PinholeCamera, port: FlatPort | None = None) -> None: ...
    @property
    def camera(self) -> PinholeCamera: ...
    @property
    def port(self) -> FlatPort | None: ...
    def project(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(N, 3) water points (housing frame) -> (N, 2) pixels; NaN rows where no path exists."""
    def backproject(
        self, pixels: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(N, 2) pixels -> (origins, unit directions), each (N, 3), rays in water; NaN for TIR."""

def water_index(salinity_psu: float, temperature_c: float, wavelength_nm: float) -> float:
    """Refractive index of water, Quan & Fry (1995)."""

def builtin_rig(name: str) -> Rig:
    """Built-in rig: "housing" (lens 5 mm behind a 10 mm acrylic port) or "tank" (50 mm air gap)."""

def rig_physical(rig: Rig | str) -> dict[str, Housing | npt.NDArray[np.float64]]:
    """{"left", "right": Housing, "left_from_right": 4x4[, "projector", "left_from_projector"]}."""

def analyze_refraction(
    rig: Rig | str,
    calib_depth_m: float = 0.6,
    range_m: tuple[float, float] = (0.3, 1.3),
    depth_step_m: float = 0.05,
    fixed_centre: bool = False,
    recommend: bool = True,
) -> dict[str, object]:
    """Error of the central approximation vs depth; keys as `uw-recon refraction analyze --json`
    ("rows", "max_depth_error_percent", "max_reprojection_px", "left", "right",
    "recommended_calib_depth_m", ...) plus "calibration" (StereoCalibration)."""

# --- calib (uw_core::calib::zhang / stereo) -------------------------------------------------

def calibrate_camera(
    object_points: npt.NDArray[np.float64],
    image_points_per_view: Sequence[Optional[npt.NDArray[np.float64]]],
    image_size: tuple[int, int],
    *,
    fix_k3: bool = False,
    fix_tangential: bool = False,
    drop_outliers: bool = False,
) -> dict[str, Any]:
    """Zhang + LM mono calibration. `object_points` (N, 3) metres, z = 0; views (N, 2) pixels or
    None. Keys: camera_matrix, dist_coeffs (k1 k2 p1 p2 k3), fx, fy, cx, cy, image_size, rms_px,
    views, per_view_rms_px, rvecs, tvecs, outliers, dropped_views, converged."""

def calibrate_stereo(
    object_points: npt.NDArray[np.float64],
    left_image_points: Sequence[Optional[npt.NDArray[np.float64]]],
    right_image_points: Sequence[Optional[npt.NDArray[np.float64]]],
    image_size: tuple[int, int],
    *,
    refine_intrinsics: bool = True,
    fix_k3: bool = False,
    fix_tangential: bool = False,
    drop_outliers: bool = False,
) -> dict[str, Any]:
    """Stereo calibration. Keys: left, right, left_mono, right_mono, R, T (x_right = R x_left + T,
    metres), left_from_right {rotation, translation_m}, baseline_m, rms_px, depth_m, views,
    per_view_rms_px, outliers, dropped_views, converged."""
# --- end calib ------------------------------------------------------------------------------

# --- synthetic data (synth) ---------------------------------------------------------------------

def render_calib_view(
    rig: Rig | str | None = None,
    index: int = 0,
    camera: str = "left",
    board: tuple[int, int] = (9, 6),
    square_mm: float = 25.0,
    calib_depth_m: float = 0.6,
    seed: int = 0,
    in_air: bool = False,
    clean: bool = False,
    scale: float = 0.25,
    supersample: int = 4,
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """View `index` of a synthetic calibration set, as `uw-recon synth calib` renders it:
    (image (H, W) uint8, true inner corners (cols*rows, 2) row-major with NaN rows outside the
    image, cam_from_board 4x4). `rig` defaults to the built-in "housing"; `camera` is "left" or
    "right"; `scale` shrinks the rig's images."""
# --- checkerboard (crates/uw-py/src/checkerboard.rs) ---------------------------------------------
import numpy as np
import numpy.typing as npt

class CheckerboardNotFound(ValueError):
    """No complete checkerboard was found; the message says why and what to change."""

def detect_checkerboard(img: npt.NDArray[np.uint8], cols: int, rows: int) -> npt.NDArray[np.float64]:
    """Inner corners of a `cols x rows` checkerboard (e.g. 9, 6) in an 8-bit grey `(h, w)` image.

    Returns `(cols*rows, 2)` float64 `(x, y)` pixel positions, centre of the top-left pixel at
    `(0, 0)`, row-major over the corner grid (`cols` per row). When `cols + rows` is odd the first
    corner is the one whose grid cell is dark (the top-left corner of an upright OpenCV-style
    board), else the one nearest the image's top-left. Raises `CheckerboardNotFound` with the
    reason (incomplete board, no structure, low contrast).
    """
# --- end checkerboard ----------------------------------------------------------------------------
# ---- rectify (crates/uw-py/src/rectify.rs) ----------------------------------------------------
import numpy as _np
import numpy.typing as _npt
from typing import Any as _Any

def stereo_rectify(
    calib: dict[str, _Any] | str,
    alpha: float = 0.0,
    depth_m: float | None = None,
    zero_disparity: bool = True,
    new_size: tuple[int, int] | None = None,
    maps: bool = True,
) -> dict[str, _Any]:
    """Bouguet stereo rectification (as OpenCV's stereoRectify).

    `calib` is a stereo calibration dict (the rig file's `calibrations[i]` form: `left`, `right`,
    `left_from_right`, `depth_m`) or a rig file path / built-in rig name (then `depth_m` picks the
    calibration, or fits one from the physical model when the rig has none). `alpha`: 0 keeps only
    valid pixels, 1 keeps every source pixel. Returns `left`, `right` (rectified cameras),
    `focal_px`, `baseline_m`, `alpha`, and float64 arrays `rect_from_left` (R1), `rect_from_right`
    (R2), `p1`, `p2` (3x4), `q` (4x4); with `maps`, float32 `(h, w)` arrays `left_map_x`,
    `left_map_y`, `right_map_x`, `right_map_y` (raw-image coordinates per rectified pixel).

def remap(img: _npt.NDArray[_Any], map_x: _npt.NDArray[_np.float32], map_y: _npt.NDArray[_np.float32]) -> _npt.NDArray[_Any]:
    """Bilinear remap with a zero border, like cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR).

    `img`: uint8, uint16 or float32, shape (h, w) or (h, w, c) with c <= 4. Output has the maps'
    shape (plus the channels) and the input dtype. Runs without the GIL on all cores.

def rectify_pair(
    calib: dict[str, _Any] | str,
    left: _npt.NDArray[_Any],
    right: _npt.NDArray[_Any],
    alpha: float = 0.0,
    depth_m: float | None = None,
) -> tuple[_npt.NDArray[_Any], _npt.NDArray[_Any]]:
    """Rectifies a raw pair (sizes must match the calibration; ValueError names both)."""

def rectify_points(
    calib: dict[str, _Any] | str,
    side: str,
    points: _npt.NDArray[_np.float64],
    alpha: float = 0.0,
    depth_m: float | None = None,
    inverse: bool = False,
) -> _npt.NDArray[_np.float64]:
    """Raw pixels (n, 2) of camera `side` ("left"/"right") -> rectified pixels; `inverse` maps back."""
# ---- end rectify ------------------------------------------------------------------------------
# --- geometry3d: triangulation, point clouds, meshes, export ------------------------------------

def triangulate_disparity(
    disparity: npt.NDArray[np.float32],
    calibration: StereoCalibration,
    confidence: npt.NDArray[np.float32] | None = None,
    min_confidence: float = 0.0,
    min_depth_m: float = 0.0,
    max_depth_m: float = float("inf"),
    frame: str = "raw_left",
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.uint32]]:
    """Points (N, 3) and their left rectified pixels (N, 2) from an (H, W) disparity map
    (inf = invalid) of the pair rectified from `calibration`; frame 'raw_left' or 'rectified_left'."""

def triangulate_refractive(
    rig: Rig, left_px: npt.NDArray[np.float64], right_px: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Exact refractive triangulation of raw pixel matches: (points (N, 3), gap_m (N,)), NaN where none."""

def project_refractive(
    rig: Rig, points: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Exact projection of left-frame points (N, 3) into both raw images: (left_px, right_px)."""

def statistical_outlier_indices(
    points: npt.NDArray[np.float64], k: int = 8, std_ratio: float = 1.0
) -> npt.NDArray[np.int64]:
    """Indices kept by statistical outlier removal (mean kNN distance <= mean + std_ratio * std)."""

def radius_outlier_indices(
    points: npt.NDArray[np.float64], radius_m: float, min_neighbours: int = 4
) -> npt.NDArray[np.int64]:
    """Indices of points with more than `min_neighbours` others within `radius_m`."""

def estimate_normals(
    points: npt.NDArray[np.float64], k: int = 12, viewpoint: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> npt.NDArray[np.float64]:
    """PCA normals (N, 3) over k neighbours, oriented toward `viewpoint`."""

def mesh_from_disparity(
    disparity: npt.NDArray[np.float32],
    calibration: StereoCalibration,
    max_edge_depth_ratio: float = 0.05,
    max_edge_px: float = 3.0,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.uint32], npt.NDArray[np.float32]]:
    """2.5-D Delaunay mesh of a disparity map: (vertices (N, 3), triangles (M, 3), uvs (N, 2))."""

def poisson_reconstruct(
    points: npt.NDArray[np.float64],
    normals: npt.NDArray[np.float64],
    resolution: int = 64,
    screening: float = 4.0,
    trim_distance_cells: float = 3.0,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.uint32], npt.NDArray[np.float64]]:
    """Screened Poisson surface of oriented points: (vertices, triangles, vertex normals)."""

def write_ply(
    path: str | PathLike[str],
    points: npt.NDArray[np.float64],
    colors: npt.NDArray[np.uint8] | None = None,
    normals: npt.NDArray[np.float64] | None = None,
    confidence: npt.NDArray[np.float32] | None = None,
    triangles: npt.NDArray[np.uint32] | None = None,
    binary: bool = True,
    double: bool = False,
) -> None:
    """Writes a PLY point cloud, or a mesh when `triangles` is given."""

def read_ply(path: str | PathLike[str]) -> dict[str, npt.NDArray[np.generic]]:
    """Reads a PLY file: 'points', 'triangles' and, where present, 'normals', 'colors', 'confidence'."""

def write_glb(
    path: str | PathLike[str],
    points: npt.NDArray[np.float64],
    triangles: npt.NDArray[np.uint32] | None = None,
    normals: npt.NDArray[np.float64] | None = None,
    colors: npt.NDArray[np.uint8] | None = None,
    uvs: npt.NDArray[np.float32] | None = None,
    texture: npt.NDArray[np.uint8] | None = None,
    opencv_to_gltf: bool = True,
) -> None:
    """Writes a binary glTF 2.0 file (mesh, or points without triangles)."""

def write_obj(
    path: str | PathLike[str],
    points: npt.NDArray[np.float64],
    triangles: npt.NDArray[np.uint32],
    normals: npt.NDArray[np.float64] | None = None,
    colors: npt.NDArray[np.uint8] | None = None,
    uvs: npt.NDArray[np.float32] | None = None,
    texture: npt.NDArray[np.uint8] | None = None,
) -> list[PathLike[str]]:
    """Writes an OBJ mesh (+ .mtl and .png with a texture); returns the written paths."""

# --- end geometry3d -----------------------------------------------------------------------------

# ---- scene (crates/uw-py/src/scene.rs) --------------------------------------------------------
def render_scene(
    scene: str = "board",
    depth_m: float = 0.6,
    pattern: str = "wave",
    bubbles: str = "none",
    seed: int = 0,
    rig: str = "housing",
    size: tuple[int, int] | None = None,
    supersample: int = 2,
    texture: str | PathLike[str] | None = None,
    calib_depth_m: float | None = None,
    out: str | PathLike[str] | None = None,
) -> dict[str, _Any]:
    """Renders a stereo scene through the rig's exact refractive model (`uw-recon synth scene`).

    `scene`: board, fish, head, seabed or "mesh:PATH"; `pattern`: wave, dots, none; `bubbles`:
    none, little-near, little-far, much-near, much-far; `size`: (width, height). Returns uint8
    (h, w, 3) `left`, `right`, `clean_left`, `clean_right`, `left_rect`, `right_rect`; float32
    `disparity` and `vertical_offset` (rectified left frame, inf where invalid), `depth` (raw
    left, metres); bool `mask`; `rig_json`, `scene_json` (str); `render_secs`. With `out`, also
    writes the files. Bad arguments raise InvalidParameterError; a missing mesh file OSError.
    """
# ---- end scene --------------------------------------------------------------------------------

# ---- pipeline (crates/uw-py/src/pipeline.rs) -----------------------------------------------------
def reconstruct(
    rig: Rig | str | PathLike[str],
    left: npt.NDArray[np.uint8],
    right: npt.NDArray[np.uint8],
    left_mask: npt.NDArray[np.bool_] | npt.NDArray[np.uint8] | None = None,
    right_mask: npt.NDArray[np.bool_] | npt.NDArray[np.uint8] | None = None,
    matcher: str = "sgm",
    *,
    depth_range_m: tuple[float, float] = (0.3, 1.0),
    working_depth_m: float | None = None,
    exact: bool = False,
    mesh: bool = True,
    poisson: bool = False,
    mask_ranges: bool = True,
    out: str | PathLike[str] | None = None,
) -> dict[str, Any]:
    """Reconstructs a raw stereo pair of `rig` (a Rig, a rig JSON path or a built-in name), as
    `uw-recon reconstruct` does. `left`/`right`: uint8 (H, W, 3) or (H, W); masks: non-zero =
    target; `matcher`: "sgm" or "semi-dense".

    Returns `disparity`, `confidence` (float32 (H, W), rectified left frame, inf where invalid),
    `points` (N, 3) float64 metres in the raw left camera frame, `colors` (N, 3) uint8, `normals`
    (N, 3), `pixels` (N, 2) uint32, `approximate_points` (with `exact`, else None), `mesh` and
    `poisson_mesh` (dicts with `vertices`, `triangles`, `normals`, `colors`, `uvs`, or None),
    `rectified_left`, `rectified_right` (uint8 (H, W, 3)), `rectified_mask` (bool or None),
    `timings` (stage -> seconds), `seconds`, `summary_json` (str). With `out`, also writes the
    output files (cloud.ply, mesh.ply/.obj/.glb, disparity.pfm/.png, summary.json).
    """

def load_scene_dir(path: str | PathLike[str]) -> dict[str, Any]:
    """Reads a `uw-recon synth scene` folder: `rig` (Rig), `left`, `right` (uint8 (H, W, 3)),
    `left_mask`, `right_mask` (bool or None), `disparity` (float32 truth or None), `mesh` (dict
    with `vertices`, `triangles`, or None), `depth_m` (float or None)."""

def score(
    result: dict[str, Any],
    truth_disparity: npt.NDArray[np.float32] | None = None,
    truth_mesh: dict[str, Any] | None = None,
) -> dict[str, float | int | None]:
    """Scores a `reconstruct` result: `bad_0_5_percent`, `bad_1_percent`, `bad_2_percent`,
    `bad_4_percent`, `bad_2_all_percent`, `epe_px`, `density_percent` (against `truth_disparity`,
    within the rectified mask), `rmse_mm`, `rmse_before_icp_mm`, `rmse_approximate_mm`,
    `rmse_approximate_before_icp_mm` (point-to-plane ICP to `truth_mesh`), `points`, `seconds`.
    None where there is no truth for a metric."""
# ---- end pipeline --------------------------------------------------------------------------------

# ---- eval (crates/uw-py/src/eval.rs) ----------------------------------------------------------
def icp_point_to_plane(
    points: npt.NDArray[np.float64],
    mesh_positions: npt.NDArray[np.float64],
    mesh_triangles: npt.NDArray[np.uint32],
    *,
    max_iterations: int | None = None,
    max_correspondence_m: float | None = None,
    trim_fraction: float | None = None,
    tolerance_m: float | None = None,
    relative_rmse: float | None = None,
    initial_target_from_source: npt.NDArray[np.float64] | None = None,
) -> dict[str, _Any]:
    """Point-to-plane ICP of `points` (N, 3) onto a triangle mesh (V, 3) / (M, 3) uint32.

    Exact point-to-triangle distances (BVH), pairs farther than `max_correspondence_m` (default
    0.02 m) rejected and the worst `trim_fraction` (default 0.05) trimmed; stops when a step
    moves points by less than `tolerance_m` (default 1e-7 m) or changes the RMSE by at most
    `relative_rmse` of it (default 1e-6), or after `max_iterations` (default 50; 0 only
    evaluates). `initial_target_from_source`: 4x4 rigid start pose (default
    identity). Returns `target_from_source` (4x4), `rmse_m` (inliers, after), `rmse_before_m`,
    `inliers`, `inliers_before`, `iterations`, `converged`. Raises InvalidParameterError for bad
    shapes or options and NumericalError when fewer than 6 points are near the mesh.
    """

def shape_metrics(
    points: npt.NDArray[np.float64],
    mesh_positions: npt.NDArray[np.float64],
    mesh_triangles: npt.NDArray[np.uint32],
    *,
    max_iterations: int | None = None,
    max_correspondence_m: float | None = None,
    trim_fraction: float | None = None,
    tolerance_m: float | None = None,
    relative_rmse: float | None = None,
    initial_target_from_source: npt.NDArray[np.float64] | None = None,
) -> dict[str, _Any]:
    """RMSE (mm) of `points` to the ground-truth mesh after ICP, as the paper reports it.

    Same arguments as `icp_point_to_plane`. Returns `rmse_mm`, `rmse_before_icp_mm`, `points`,
    `inliers`, `iterations`, `converged`.
    """

def load_middlebury(dir: str | PathLike[str]) -> dict[str, _Any]:
    """Loads a Middlebury 2014/2021/MiddEval3 folder (calib.txt, im0.png, im1.png, optional
    disp0.pfm or disp0GT.pfm, optional mask0nocc.png).

    Returns `left`, `right` (uint8 (H, W, 3)), `disparity` (float32 (H, W), inf unknown, or
    None), `mask` (uint8 (H, W), 255 non-occluded / 128 occluded / 0 unknown, or None), `calib`
    (dict: `cam0`, `cam1` (3, 3), `doffs`, `baseline_mm`, `width`, `height`, `ndisp`, `isint`,
    `vmin`, `vmax`, `dyavg`, `dymax`; optional keys None), `focal_px`, `baseline_m`. Depth in
    metres: `baseline_m * focal_px / (disparity + doffs)`. A missing file raises OSError; bad
    content FormatError naming the file and the key.
    """
# ---- end eval ---------------------------------------------------------------------------------
# --- metrics and PFM (uw_core::metrics, uw_core::pfm) ---------------------------------------------

def disparity_metrics(
    estimate: npt.NDArray[np.float32],
    truth: npt.NDArray[np.float32],
    mask: Optional[npt.NDArray[np.uint8]] = None,
) -> dict[str, float]:
    """Middlebury-style scores (invalid = non-finite): bad_0_5_percent, bad_1_percent,
    bad_2_percent, bad_4_percent, bad_2_all_percent, epe_px, density_percent, gt_pixels,
    evaluated_pixels. Errors are over pixels where both maps are finite (inside the mask)."""

def read_pfm(path: str | PathLike[str]) -> npt.NDArray[np.float32]:
    """Reads a grey PFM as a float32 (H, W) array, top row first."""

def write_pfm(path: str | PathLike[str], image: npt.NDArray[np.float32]) -> None:
    """Writes a float32 (H, W) array as a grey little-endian PFM."""

def process_recording_json(
    input: str | PathLike[str],
    output: str | PathLike[str] | None = None,
    *,
    first_pair: int = 0,
    max_pairs: int | None = None,
    matcher: str = "sgm",
    depth_range_m: tuple[float, float] = (0.3, 1.0),
    score: bool = True,
    rig: str | PathLike[str] | None = None,
) -> str:
    """Processes pairs first_pair..first_pair+max_pairs of an MCAP recording (as `uw-recon
    process`); writes their results to `output` (MCAP) and returns the summary as JSON text
    (`frames_read`, `pairs`, `processed`, `failed`, `pairs_per_second`, `rmse_mm`, `frames`)."""

def synth_sequence(
    out: str | PathLike[str],
    frames: int,
    *,
    size: tuple[int, int] = (640, 480),
    fps: float = 30.0,
    seed: int = 0,
    depth_m: float = 0.6,
    jitter_ms: float = 1.0,
    drop_probability: float = 0.02,
    supersample: int = 2,
    rig: str = "housing",
) -> tuple[int, int, int]:
    """Renders a swimming fish into an MCAP recording (as `uw-recon synth sequence`); returns
    (frames, dropped_left, dropped_right)."""
