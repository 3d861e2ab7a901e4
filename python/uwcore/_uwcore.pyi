"""Type stubs for the native module `uwcore._uwcore`.

Every function that returns more than one value returns a record: a frozen class whose
attributes (read-only properties here) are numpy arrays, numbers, strings, other records or
lists of them, with `to_dict()`. `tests/python/test_stubs.py` runs `mypy.stubtest` on this file
against the compiled module: a function, class or attribute added or renamed without its stub
fails the tests.
"""

from collections.abc import Sequence
from os import PathLike
from typing import Any, final

import numpy as np
import numpy.typing as npt
from typing_extensions import Self

__version__: str
SCORE_FIELDS: list[str]
"""The names of the one metrics record's fields (`Scores`, and the keys of every JSON output that
carries scores), in order."""

_F32 = npt.NDArray[np.float32]
_F64 = npt.NDArray[np.float64]
_U8 = npt.NDArray[np.uint8]
_U32 = npt.NDArray[np.uint32]
_Bool = npt.NDArray[np.bool_]
_Path = str | PathLike[str]

# --- errors -------------------------------------------------------------------------------------

class UwError(Exception): ...
class InvalidParameterError(UwError): ...
class FormatError(UwError): ...
class MismatchError(UwError): ...
class NumericalError(UwError): ...
class DeviceError(UwError): ...

# --- cameras and rigs ---------------------------------------------------------------------------

@final
class PinholeCamera:
    """Central camera: pinhole intrinsics plus OpenCV distortion (k1, k2, p1, p2, k3)."""

    def __new__(
        cls,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        distortion: list[float] | None = None,
    ) -> Self: ...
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

@final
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

@final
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

@final
class DisparityResult:
    """`sgm` / `semi_dense` output: float32 (H, W) maps, rectified left frame."""

    @property
    def disparity(self) -> _F32:
        """x_left - x_right, inf where invalid."""
    @property
    def confidence(self) -> _F32:
        """In [0, 1], 0 where invalid."""
    def to_dict(self) -> dict[str, Any]: ...

@final
class DisparityBounds:
    """Per-pixel disparity interval [lo, hi] (lo > hi: no search), float32 (H, W)."""

    @property
    def lo(self) -> _F32: ...
    @property
    def hi(self) -> _F32: ...
    def to_dict(self) -> dict[str, Any]: ...

def sgm(
    left: _U8,
    right: _U8,
    num_disparities: int = 128,
    min_disparity: int = 0,
    p1: int = 7,
    p2: int = 100,
    eight_paths: bool = True,
    uniqueness: float = 0.03,
    lr_max_diff: float = 1.0,
    speckle_size: int = 100,
    mask: _U8 | None = None,
    bounds_lo: _F32 | None = None,
    bounds_hi: _F32 | None = None,
    five_paths: bool = False,
    three_way: bool = False,
) -> DisparityResult:
    """Census + semi-global matching on a rectified grey pair; inf = invalid.

    bounds_lo/bounds_hi (float32, image size, both or neither; e.g. a `DisparityBounds`' lo and
    hi): per-pixel disparity interval [lo, hi]; the search shrinks to their union inside the mask
    and no pixel leaves its own. five_paths: one downward sweep over 5 directions (OpenCV's
    MODE_SGBM set), overrides eight_paths. three_way: one downward sweep over 3 directions
    (left-to-right, right-to-left, top: OpenCV's MODE_SGBM_3WAY set), the fastest; overrides
    both."""

# --- learned (CNN) matchers -------------------------------------------------------------------

def segment(
    image: _U8,
    model: str | PathLike[str] | None = None,
    backend: str = "auto",
    *,
    working_width: int | None = ...,  # 320 (the training width)
    probabilities: bool = False,
) -> _Bool | _F32:
    """The target of an RGB uint8 image (H, W, 3) by the segmentation U-Net: bool (H, W), or
    with `probabilities=True` P(target) float32 (H, W). The network runs at `working_width` px
    (the image resized keeping its aspect; None: the native size), edge-padded to its multiple;
    P(target) is upsampled bilinearly and thresholded at 0.5, components under 5 % of the
    largest dropped. `model`: None (the shipped models/unet/model.onnx) or an ONNX file
    (input RGB / 255 - 0.5, output the softmax over (background, target)); `backend`: auto,
    wgpu, ort or cpu."""

def restore(
    image: _U8,
    mask: _Bool | _U8 | None = None,
    model: str | PathLike[str] | None = None,
    backend: str = "auto",
) -> _U8:
    """The clean texture (pattern and bubbles removed) of an RGB uint8 image (H, W, 3) by the
    restoration CNN: uint8 (H, W, 3). With `mask` (non-zero = target) only the mask's bounding
    box plus a 16 px margin is restored, the rest stays as given. `model`: None (the shipped
    models/restore/model.onnx) or an ONNX file (input and output RGB / 255 - 0.5); `backend`:
    auto, wgpu, ort or cpu."""

def cnn_features(
    image: _U8,
    matcher: str = "ms-cnn-fcn",
    model: str | None = None,
    backend: str = "auto",
) -> _F32:
    """Features (C, H, W) float32 of a grey uint8 image (H, W) by a learned matcher's feature
    network ("mc-cnn-fast", "ms-cnn-lin", "ms-cnn-fcn"); the network sees the image / 255 at
    zero mean and unit variance over the image (as in training).
    `model`: None (the shipped default weights), a shipped model's name ("ms-cnn-lin",
    "ms-cnn-lin-trans", ...) or a features ONNX file; `backend`: auto, wgpu, ort or cpu."""

def cost_volume(
    left_features: _F32,
    right_features: _F32,
    min_disparity: int = 0,
    num_disparities: int = 128,
    head: str | None = None,
) -> _F32:
    """Cost volume (H, W, num_disparities) float32 of two (C, H, W) feature maps, left to
    right: entry k of pixel (y, x) is the cost of disparity min_disparity + k (left x against
    right x - d); lower is better, inf where the right pixel is outside the image. `head`: None
    (dot product: cost = -similarity), a matcher name ("ms-cnn-fcn": its shipped head), a
    shipped model's name, or a head ONNX file."""

def match_cnn(
    left: _U8,
    right: _U8,
    matcher: str = "ms-cnn-fcn",
    min_disparity: int = 0,
    num_disparities: int = 128,
    model: str | None = None,
    head: str | None = None,
    backend: str = "auto",
    aggregate: str = "sgm",
    mask: _U8 | None = None,
) -> tuple[_F32, _F32]:
    """Matches a rectified grey pair with a learned matcher: (disparity, confidence) float32
    (H, W), disparity left-to-right, inf where invalid. `aggregate`: "sgm" (SGM on the
    quantised CNN cost) or "none" (winner-take-all, sub-pixel parabola, left-right check,
    confidence from the cost margin); `mask` (non-zero = target) crops the work. `head` goes
    with a features file in `model` (ms-cnn-fcn)."""

def disparity_bounds_from_masks(
    left_mask: _U8,
    right_mask: _U8 | None = None,
    lo: float = 0.0,
    hi: float = 127.0,
    margin_px: float = 2.0,
) -> DisparityBounds:
    """Per-pixel disparity bounds from rectified target masks (right mask row extents)."""

# --- semi-dense matching (h/semidense: uw_core::stereo::semidense) -----------------------------

def semi_dense(
    left: _U8,
    right: _U8,
    min_disparity: int = 0,
    num_disparities: int = 128,
    mask: _U8 | None = None,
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
) -> DisparityResult:
    """ELAS-like semi-dense matching on a rectified grey pair; inf = invalid.

    Support points on a `support_step` grid, a Delaunay plane prior, and a dense search near it.
    Pixels with a mean horizontal gradient below `min_texture` grey levels stay invalid."""

# --- end semi-dense matching ---------------------------------------------------------------------

# --- refraction (flat ports, built-in rigs, depth-dependent calibration analysis) ---------------

@final
class FlatPort:
    """Planar port in the camera frame: air gap, glass slab, water (metres, refractive indices);
    `n_air` defaults to 1.000277, `normal` to the optical axis (0, 0, 1)."""

    def __new__(
        cls,
        lens_to_glass_m: float,
        glass_thickness_m: float,
        n_glass: float,
        n_water: float,
        n_air: float = ...,
        normal: tuple[float, float, float] | list[float] = ...,
    ) -> Self: ...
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

@final
class Housing:
    """Camera (or projector) behind an optional flat port; exact refractive projection."""

    def __new__(cls, camera: PinholeCamera, port: FlatPort | None = None) -> Self: ...
    @property
    def camera(self) -> PinholeCamera: ...
    @property
    def port(self) -> FlatPort | None: ...
    def project(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(N, 3) water points (housing frame) -> (N, 2) pixels; NaN rows where no path exists."""
    def backproject(self, pixels: _F64) -> Rays:
        """(N, 2) pixels -> rays in water from the outer port surface; NaN rows for TIR."""

@final
class Rays:
    """`Housing.backproject` output, one row per pixel."""

    @property
    def origins(self) -> _F64:
        """(N, 3) metres, housing frame, on the outer port surface."""
    @property
    def directions(self) -> _F64:
        """(N, 3) unit directions in water."""
    def to_dict(self) -> dict[str, Any]: ...

@final
class PhysicalRig:
    """`rig_physical` output: the housings and their poses in the left frame."""

    @property
    def left(self) -> Housing: ...
    @property
    def right(self) -> Housing: ...
    @property
    def left_from_right(self) -> _F64:
        """4x4."""
    @property
    def projector(self) -> Housing | None: ...
    @property
    def left_from_projector(self) -> _F64 | None:
        """4x4, or None without a projector."""
    def to_dict(self) -> dict[str, Any]: ...

@final
class CentralFit:
    """The pinhole camera fitted to one refractive camera at the calibration depth."""

    @property
    def camera(self) -> PinholeCamera: ...
    @property
    def centre_offset_m(self) -> float: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def max_px(self) -> float: ...
    @property
    def num_points(self) -> int: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class DepthRow:
    """One depth of `analyze_refraction`: errors of the central approximation there."""

    @property
    def depth_m(self) -> float: ...
    @property
    def depth_error_percent(self) -> float: ...
    @property
    def depth_error_rms_percent(self) -> float: ...
    @property
    def reprojection_px(self) -> float: ...
    @property
    def reprojection_rms_px(self) -> float: ...
    @property
    def point_error_mm(self) -> float:
        """A report figure, millimetres."""
    @property
    def num_points(self) -> int: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class RefractionAnalysis:
    """`analyze_refraction` output (the fields of `uw-recon refraction analyze --json`)."""

    @property
    def calib_depth_m(self) -> float: ...
    @property
    def centre(self) -> str:
        """ "free" or "fixed"."""
    @property
    def left(self) -> CentralFit: ...
    @property
    def right(self) -> CentralFit: ...
    @property
    def rows(self) -> list[DepthRow]: ...
    @property
    def max_depth_error_percent(self) -> float: ...
    @property
    def max_reprojection_px(self) -> float: ...
    @property
    def calibration(self) -> StereoCalibration: ...
    @property
    def recommended_calib_depth_m(self) -> float | None:
        """With `recommend`: the calibration depth with the smallest worst depth error."""
    @property
    def recommended_max_depth_error_percent(self) -> float | None: ...
    def to_dict(self) -> dict[str, Any]: ...

def water_index(salinity_psu: float, temperature_c: float, wavelength_nm: float) -> float:
    """Refractive index of water, Quan & Fry (1995)."""

def builtin_rig(name: str) -> Rig:
    """Built-in rig: "housing" (lens 5 mm behind a 10 mm acrylic port) or "tank" (50 mm air gap)."""

def rig_physical(rig: Rig | str) -> PhysicalRig:
    """The physical (exact refractive) description of a rig; InvalidParameterError without one."""

def analyze_refraction(
    rig: Rig | str,
    calib_depth_m: float = 0.6,
    range_m: tuple[float, float] = ...,
    depth_step_m: float = 0.05,
    fixed_centre: bool = False,
    recommend: bool = True,
) -> RefractionAnalysis:
    """Error of the central approximation vs depth (`uw-recon refraction analyze`); `range_m`
    defaults to (0.3, 1.3) m."""

# --- calib (uw_core::calib::zhang / stereo / folder) --------------------------------------------

@final
class OutlierView:
    """A view whose reprojection error is far above the others'."""

    @property
    def view(self) -> int: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def reason(self) -> str: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class MonoCalibration:
    """`calibrate_camera` output."""

    @property
    def camera(self) -> PinholeCamera:
        """The calibrated camera: `k_matrix()`, `distortion` (k1 k2 p1 p2 k3), fx, fy, cx, cy."""
    @property
    def rms_px(self) -> float: ...
    @property
    def views(self) -> list[int]:
        """Indices of the views used."""
    @property
    def per_view_rms_px(self) -> list[float]: ...
    @property
    def cam_from_board(self) -> _F64:
        """(V, 4, 4) board pose in the camera for each used view."""
    @property
    def outliers(self) -> list[OutlierView]: ...
    @property
    def dropped_views(self) -> list[int]: ...
    @property
    def iterations(self) -> int: ...
    @property
    def converged(self) -> bool: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class StereoCalibrationResult:
    """`calibrate_stereo` output."""

    @property
    def calibration(self) -> StereoCalibration:
        """Depth tag: the median board distance along the left optical axis."""
    @property
    def left(self) -> MonoCalibration: ...
    @property
    def right(self) -> MonoCalibration: ...
    @property
    def left_from_right(self) -> _F64:
        """4x4 right camera pose in the left frame."""
    @property
    def right_from_left(self) -> _F64:
        """4x4 inverse: OpenCV's [R T; 0 0 0 1] (x_right = R x_left + T, metres)."""
    @property
    def baseline_m(self) -> float: ...
    @property
    def depth_m(self) -> float | None: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def views(self) -> list[int]: ...
    @property
    def per_view_rms_px(self) -> list[float]: ...
    @property
    def outliers(self) -> list[OutlierView]: ...
    @property
    def dropped_views(self) -> list[int]: ...
    @property
    def converged(self) -> bool: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class RejectedView:
    """A view (or one camera of it) that an image calibration did not use."""

    @property
    def view(self) -> int:
        """Index in the input (sorted by id for a folder)."""
    @property
    def id(self) -> str:
        """The <id> of left_<id>.png, or the index as text."""
    @property
    def camera(self) -> str:
        """ "left", "right" or "stereo"."""
    @property
    def reason(self) -> str: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class ReportedOutlier:
    """An outlier of the mono ("left", "right") or joint ("stereo") fit, kept or dropped."""

    @property
    def view(self) -> int: ...
    @property
    def id(self) -> str: ...
    @property
    def camera(self) -> str: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def reason(self) -> str: ...
    @property
    def dropped(self) -> bool: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class ImageCalibration:
    """`calibrate_stereo_images` / `calibrate_stereo_folder` output."""

    @property
    def stereo(self) -> StereoCalibrationResult:
        """The fit; its view indices index `view_ids`."""
    @property
    def view_ids(self) -> list[str]: ...
    @property
    def rejected(self) -> list[RejectedView]: ...
    @property
    def outliers(self) -> list[ReportedOutlier]: ...
    def to_dict(self) -> dict[str, Any]: ...

def calibrate_camera(
    object_points: _F64,
    image_points_per_view: Sequence[_F64 | None],
    image_size: tuple[int, int],
    *,
    fix_k3: bool = False,
    fix_tangential: bool = False,
    drop_outliers: bool = False,
) -> MonoCalibration:
    """Zhang + LM mono calibration. `object_points` (N, 3) metres, z = 0; views (N, 2) pixels or
    None; `image_size` (width, height)."""

def calibrate_stereo(
    object_points: _F64,
    left_image_points: Sequence[_F64 | None],
    right_image_points: Sequence[_F64 | None],
    image_size: tuple[int, int],
    *,
    refine_intrinsics: bool = True,
    fix_k3: bool = False,
    fix_tangential: bool = False,
    drop_outliers: bool = False,
) -> StereoCalibrationResult:
    """Stereo calibration from corners: each camera alone, then the joint fit."""

def calibrate_stereo_images(
    left_images: Sequence[_U8],
    right_images: Sequence[_U8],
    cols: int,
    rows: int,
    square_m: float,
    *,
    refine_intrinsics: bool = True,
    fix_k3: bool = False,
    fix_tangential: bool = False,
    drop_outliers: bool = False,
) -> ImageCalibration:
    """Stereo calibration from pairs of 8-bit grey (H, W) images of a `cols x rows` inner-corner
    board with `square_m` squares (the code behind `uw-recon calibrate`). Views whose board is not
    found whole are rejected with the detector's reason. MismatchError for unpaired lists or
    images of one camera with different sizes."""

def calibrate_stereo_folder(
    dir: _Path,
    cols: int,
    rows: int,
    square_m: float,
    *,
    refine_intrinsics: bool = True,
    fix_k3: bool = False,
    fix_tangential: bool = False,
    drop_outliers: bool = False,
) -> ImageCalibration:
    """`calibrate_stereo_images` on a folder of left_<id>.png / right_<id>.png pairs, exactly as
    `uw-recon calibrate DIR` (without writing a rig file); a view missing a file is rejected."""

@final
class PortFit:
    """`fit_ports_folder` output (`uw_core::calib::port::PortFit`)."""

    rig: Rig
    lens_to_glass_m: tuple[float, float]
    lens_to_glass_std_m: tuple[float | None, float | None]
    tilt_rad: tuple[tuple[float, float], tuple[float, float]] | None
    rms_px: float
    start_rms_px: float
    largest_prior_shift_sigma: float
    converged: bool
    def to_dict(self) -> dict[str, Any]: ...

def fit_ports_folder(
    dir: _Path,
    rig: Rig,
    cols: int,
    rows: int,
    square_m: float,
    *,
    glass_thickness_m: float,
    n_glass: float,
    n_water: float,
    initial_lens_to_glass_m: float = 0.01,
    fit_tilt: bool = False,
) -> PortFit:
    """The port fit, as `uw-recon calibrate DIR --append --fit-port`: calibrates the under-water
    pairs of `dir`, then fits each camera's lens-to-glass distance (and with `fit_tilt` the port
    tilt) by bundle adjustment of the exact refractive model, with the cameras of `rig`'s in-air
    calibration. The returned rig has the physical section, and the new calibration in place of
    the in-air one (whose cameras are now the physical section's); `rig` is not changed. ValueError naming the fix for a rig without an in-air calibration."""

def board_points(cols: int, rows: int, square_m: float) -> _F64:
    """Inner-corner positions (cols*rows, 3), metres, z = 0, in the detector's row-major order."""

# --- end calib ------------------------------------------------------------------------------

# --- synthetic data (synth) ---------------------------------------------------------------------

@final
class CalibView:
    """`render_calib_view` output: one camera's image of a calibration view and its truth."""

    @property
    def image(self) -> _U8:
        """(H, W) grey."""
    @property
    def corners_px(self) -> _F64:
        """(cols*rows, 2) true inner corners, row-major, NaN rows outside the image."""
    @property
    def cam_from_board(self) -> _F64:
        """4x4 board pose in this camera."""
    def to_dict(self) -> dict[str, Any]: ...

def render_calib_view(
    rig: Rig | str | None = None,
    index: int = 0,
    camera: str = "left",
    board: tuple[int, int] = ...,
    square_m: float = 0.025,
    calib_depth_m: float = 0.6,
    seed: int = 0,
    in_air: bool = False,
    clean: bool = False,
    scale: float = 0.25,
    supersample: int = 4,
) -> CalibView:
    """View `index` of a synthetic calibration set, as `uw-recon synth calib` renders it. `rig`
    defaults to the built-in "housing"; `camera` is "left" or "right"; `board` (inner corners)
    defaults to (9, 6); `scale` shrinks the rig's images."""

# --- checkerboard (crates/uw-py/src/checkerboard.rs) ---------------------------------------------

class CheckerboardNotFound(ValueError):
    """No complete checkerboard was found; the message says why and what to change."""

def detect_checkerboard(img: _U8, cols: int, rows: int) -> _F64:
    """Inner corners of a `cols x rows` checkerboard (e.g. 9, 6) in an 8-bit grey `(h, w)` image.

    Returns `(cols*rows, 2)` float64 `(x, y)` pixel positions, centre of the top-left pixel at
    `(0, 0)`, row-major over the corner grid (`cols` per row). When `cols + rows` is odd the first
    corner is the one whose grid cell is dark (the top-left corner of an upright OpenCV-style
    board), else the one nearest the image's top-left. Raises `CheckerboardNotFound` with the
    reason (incomplete board, no structure, low contrast).
    """

# --- end checkerboard ----------------------------------------------------------------------------

# ---- rectify (crates/uw-py/src/rectify.rs) ----------------------------------------------------

@final
class StereoRectification:
    """`stereo_rectify` output (Bouguet, as OpenCV's stereoRectify)."""

    @property
    def left(self) -> PinholeCamera:
        """Rectified left camera (no distortion)."""
    @property
    def right(self) -> PinholeCamera: ...
    @property
    def focal_px(self) -> float: ...
    @property
    def baseline_m(self) -> float: ...
    @property
    def alpha(self) -> float: ...
    @property
    def rect_from_left(self) -> _F64:
        """R1, 3x3."""
    @property
    def rect_from_right(self) -> _F64:
        """R2, 3x3."""
    @property
    def p1(self) -> _F64:
        """3x4."""
    @property
    def p2(self) -> _F64:
        """3x4."""
    @property
    def q(self) -> _F64:
        """4x4 disparity-to-depth."""
    @property
    def left_map_x(self) -> _F32 | None:
        """With `maps`: raw-image x per rectified pixel, (h, w)."""
    @property
    def left_map_y(self) -> _F32 | None: ...
    @property
    def right_map_x(self) -> _F32 | None: ...
    @property
    def right_map_y(self) -> _F32 | None: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class RectifiedPair:
    """`rectify_pair` output, the dtype and channels of the input."""

    @property
    def rectified_left(self) -> npt.NDArray[Any]: ...
    @property
    def rectified_right(self) -> npt.NDArray[Any]: ...
    def to_dict(self) -> dict[str, Any]: ...

_Calib = StereoCalibration | dict[str, Any] | str

def stereo_rectify(
    calib: _Calib,
    alpha: float = 0.0,
    depth_m: float | None = None,
    zero_disparity: bool = True,
    new_size: tuple[int, int] | None = None,
    maps: bool = True,
) -> StereoRectification:
    """Bouguet stereo rectification (as OpenCV's stereoRectify).

    `calib` is a StereoCalibration, a stereo calibration dict (the rig file's `calibrations[i]`
    form: `left`, `right`, `left_from_right`, `depth_m`) or a rig file path / built-in rig name
    (then `depth_m` picks the calibration, or fits one from the physical model when the rig has
    none). `alpha`: 0 keeps only valid pixels, 1 keeps every source pixel."""

def remap(img: npt.NDArray[Any], map_x: _F32, map_y: _F32) -> npt.NDArray[Any]:
    """Bilinear remap with a zero border, like cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR).

    `img`: uint8, uint16 or float32, shape (h, w) or (h, w, c) with c <= 4. Output has the maps'
    shape (plus the channels) and the input dtype. Runs without the GIL on all cores."""

def rectify_pair(
    calib: _Calib,
    left: npt.NDArray[Any],
    right: npt.NDArray[Any],
    alpha: float = 0.0,
    depth_m: float | None = None,
) -> RectifiedPair:
    """Rectifies a raw pair (sizes must match the calibration; ValueError names both)."""

def rectify_points(
    calib: _Calib,
    side: str,
    points: _F64,
    alpha: float = 0.0,
    depth_m: float | None = None,
    inverse: bool = False,
) -> _F64:
    """Raw pixels (n, 2) of camera `side` ("left"/"right") -> rectified pixels; `inverse` maps back."""

# ---- end rectify ------------------------------------------------------------------------------
# --- geometry3d: triangulation, point clouds, meshes, export ------------------------------------

@final
class Mesh:
    """A triangle mesh (`uw_core::mesh::TriMesh`), metres."""

    def __new__(
        cls,
        positions: _F64,
        triangles: _U32,
        normals: _F64 | None = None,
        colors: _U8 | None = None,
        uvs: _F32 | None = None,
    ) -> Self:
        """Checks shapes and that every index is in range."""
    @property
    def positions(self) -> _F64:
        """(N, 3) vertex positions."""
    @property
    def triangles(self) -> _U32:
        """(M, 3) vertex indices."""
    @property
    def normals(self) -> _F64 | None: ...
    @property
    def colors(self) -> _U8 | None: ...
    @property
    def uvs(self) -> _F32 | None:
        """(N, 2), origin at the texture's top-left corner."""
    def to_dict(self) -> dict[str, Any]: ...

@final
class DisparityCloud:
    """`triangulate_disparity` output."""

    @property
    def points(self) -> _F64:
        """(N, 3) metres in the requested frame."""
    @property
    def pixels(self) -> _U32:
        """(N, 2) rectified left pixel (x, y) of each point."""
    def to_dict(self) -> dict[str, Any]: ...

@final
class RefractivePoints:
    """`triangulate_refractive` output, NaN rows where a match has no solution."""

    @property
    def points(self) -> _F64:
        """(N, 3) ray midpoints, metres, left camera frame."""
    @property
    def gap_m(self) -> _F64:
        """(N,) closest distance between the two rays."""
    def to_dict(self) -> dict[str, Any]: ...

@final
class StereoPixels:
    """`project_refractive` output, NaN where a point does not image."""

    @property
    def left_px(self) -> _F64: ...
    @property
    def right_px(self) -> _F64: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class PlyData:
    """`read_ply` output."""

    @property
    def positions(self) -> _F64: ...
    @property
    def triangles(self) -> _U32:
        """(M, 3); (0, 3) for a point cloud."""
    @property
    def normals(self) -> _F64 | None: ...
    @property
    def colors(self) -> _U8 | None: ...
    @property
    def confidence(self) -> _F32 | None: ...
    def to_dict(self) -> dict[str, Any]: ...

def triangulate_disparity(
    disparity: _F32,
    calibration: StereoCalibration,
    *,
    alpha: float = 0.0,
    confidence: _F32 | None = None,
    min_confidence: float = 0.0,
    min_depth_m: float = 0.0,
    max_depth_m: float = float("inf"),
    frame: str = "raw_left",
) -> DisparityCloud:
    """Points of an (H, W) disparity map (inf = invalid) of the pair rectified from
    `calibration`; frame 'raw_left' or 'rectified_left'."""

def triangulate_refractive(rig: Rig, left_px: _F64, right_px: _F64) -> RefractivePoints:
    """Exact refractive triangulation of raw pixel matches through the rig's housings."""

def project_refractive(rig: Rig, points: _F64) -> StereoPixels:
    """Exact projection of left-frame points (N, 3) into both raw images."""

def statistical_outlier_indices(
    points: _F64, k: int = 8, std_ratio: float = 1.0
) -> npt.NDArray[np.int64]:
    """Indices kept by statistical outlier removal (mean kNN distance <= mean + std_ratio * std)."""

def radius_outlier_indices(
    points: _F64, radius_m: float, min_neighbours: int = 4
) -> npt.NDArray[np.int64]:
    """Indices of points with more than `min_neighbours` others within `radius_m`."""

def estimate_normals(
    points: _F64, k: int = 12, viewpoint: tuple[float, float, float] = ...
) -> _F64:
    """PCA normals (N, 3) over k neighbours, oriented toward `viewpoint` (default: the origin)."""

def mesh_from_disparity(
    disparity: _F32,
    calibration: StereoCalibration,
    *,
    alpha: float = 0.0,
    mask: _U8 | None = None,
    max_edge_depth_ratio: float = 0.05,
    max_edge_px: float = 3.0,
) -> Mesh:
    """2.5-D Delaunay mesh of a disparity map, with `uvs` into the left rectified image."""

def poisson_reconstruct(
    points: _F64,
    normals: _F64,
    *,
    resolution: int = 64,
    screening: float = 4.0,
    trim_distance_cells: float = 3.0,
) -> Mesh:
    """Screened Poisson surface of oriented points, with vertex normals."""

def write_ply(
    path: _Path,
    points: _F64,
    *,
    colors: _U8 | None = None,
    normals: _F64 | None = None,
    confidence: _F32 | None = None,
    triangles: _U32 | None = None,
    binary: bool = True,
    double: bool = False,
) -> None:
    """Writes a PLY point cloud, or a mesh when `triangles` is given."""

def read_ply(path: _Path) -> PlyData:
    """Reads a PLY file (ASCII or binary)."""

def write_glb(
    path: _Path,
    points: _F64,
    *,
    triangles: _U32 | None = None,
    normals: _F64 | None = None,
    colors: _U8 | None = None,
    uvs: _F32 | None = None,
    texture: _U8 | None = None,
    opencv_to_gltf: bool = True,
) -> None:
    """Writes a binary glTF 2.0 file (mesh, or points without triangles)."""

def write_obj(
    path: _Path,
    points: _F64,
    triangles: _U32,
    *,
    normals: _F64 | None = None,
    colors: _U8 | None = None,
    uvs: _F32 | None = None,
    texture: _U8 | None = None,
) -> list[PathLike[str]]:
    """Writes an OBJ mesh (+ .mtl and .png with a texture); returns the written paths."""

# --- end geometry3d -----------------------------------------------------------------------------

# ---- scene (crates/uw-py/src/scene.rs) --------------------------------------------------------

@final
class SceneRender:
    """`render_scene` output; names as in `SceneDir`, which `load_scene_dir` reads back."""

    @property
    def rig(self) -> Rig:
        """Scaled cameras, with the central calibration fitted at the calibration depth."""
    @property
    def left(self) -> _U8:
        """Raw left image, (H, W, 3)."""
    @property
    def right(self) -> _U8: ...
    @property
    def clean_left(self) -> _U8:
        """Without pattern and bubbles."""
    @property
    def clean_right(self) -> _U8: ...
    @property
    def rectified_left(self) -> _U8 | None: ...
    @property
    def rectified_right(self) -> _U8 | None: ...
    @property
    def disparity(self) -> _F32 | None:
        """Ground truth, rectified left frame, inf where invalid."""
    @property
    def vertical_offset(self) -> _F32 | None:
        """Residual y' - y of true matches, rectified left frame."""
    @property
    def depth(self) -> _F32:
        """Metres along the left optical axis, raw left frame, inf off the target."""
    @property
    def left_mask(self) -> _Bool:
        """Raw left pixels that see the target."""
    @property
    def right_mask(self) -> _Bool:
        """Raw right pixels that see the target."""
    @property
    def mesh(self) -> Mesh:
        """The target surface, left camera frame."""
    @property
    def depth_m(self) -> float: ...
    @property
    def scene_json(self) -> str: ...
    @property
    def render_secs(self) -> float: ...
    @property
    def truth_secs(self) -> float: ...
    def to_dict(self) -> dict[str, Any]: ...

def render_scene(
    scene: str = "board",
    depth_m: float = 0.6,
    pattern: str = "wave",
    bubbles: str = "none",
    seed: int = 0,
    rig: str = "housing",
    size: tuple[int, int] | None = None,
    supersample: int = 2,
    texture: _Path | None = None,
    calib_depth_m: float | None = None,
    out: _Path | None = None,
) -> SceneRender:
    """Renders a stereo scene through the rig's exact refractive model (`uw-recon synth scene`).

    `scene`: board, fish, head, seabed or "mesh:PATH"; `pattern`: wave, dots, none; `bubbles`:
    none, little-near, little-far, much-near, much-far; `size`: (width, height). With `out`, also
    writes the files. Bad arguments raise InvalidParameterError; a missing mesh file OSError.
    """

# ---- end scene --------------------------------------------------------------------------------

# ---- pipeline (crates/uw-py/src/pipeline.rs) -----------------------------------------------------

@final
class Reconstruction:
    """`reconstruct` output: the fields of `uw_pipeline::Reconstruction`."""

    @property
    def disparity(self) -> _F32:
        """(H, W), rectified left frame, inf where invalid."""
    @property
    def confidence(self) -> _F32: ...
    @property
    def points(self) -> _F64:
        """(N, 3) metres, raw left camera frame."""
    @property
    def colors(self) -> _U8 | None: ...
    @property
    def normals(self) -> _F64 | None: ...
    @property
    def pixels(self) -> _U32:
        """(N, 2) rectified left pixel (x, y) of each point."""
    @property
    def approximate_points(self) -> _F64 | None:
        """With `exact`: the approximate-model points of the same matches."""
    @property
    def mesh(self) -> Mesh | None: ...
    @property
    def poisson_mesh(self) -> Mesh | None: ...
    @property
    def rectified_left(self) -> _U8: ...
    @property
    def rectified_right(self) -> _U8: ...
    @property
    def rectified_mask(self) -> _Bool | None: ...
    @property
    def rectified_right_mask(self) -> _Bool | None: ...
    @property
    def texture(self) -> _U8:
        """The mesh texture and cloud colours (the rectified left image, restored with
        texture="recovered")."""
    @property
    def truth_mask(self) -> _Bool | None:
        """The rectified left mask given with the input: the truth of `mask_iou` and `score`."""
    @property
    def mask_iou(self) -> float | None:
        """IoU of the left mask used with the masks given (rectified left frame)."""
    @property
    def disparity_range(self) -> tuple[int, int]:
        """(min_disparity, num_disparities) of the depth range."""
    @property
    def searched_range(self) -> tuple[int, int]:
        """(min_disparity, num_disparities) searched."""
    @property
    def calibration_depth_m(self) -> float | None: ...
    @property
    def matcher(self) -> str: ...
    @property
    def timings(self) -> dict[str, float]:
        """Seconds per stage, in pipeline order."""
    @property
    def seconds(self) -> float: ...
    @property
    def summary_json(self) -> str: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class SceneDir:
    """`load_scene_dir` output: a `uw-recon synth scene` folder."""

    @property
    def rig(self) -> Rig: ...
    @property
    def left(self) -> _U8: ...
    @property
    def right(self) -> _U8: ...
    @property
    def left_mask(self) -> _Bool | None: ...
    @property
    def right_mask(self) -> _Bool | None: ...
    @property
    def disparity(self) -> _F32 | None: ...
    @property
    def mesh(self) -> Mesh | None: ...
    @property
    def depth_m(self) -> float | None: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class Scores:
    """`score` output; None where there is no truth for a metric. Millimetres only in `*_mm`."""

    @property
    def bad_0_5_percent(self) -> float | None: ...
    @property
    def bad_1_percent(self) -> float | None: ...
    @property
    def bad_2_percent(self) -> float | None: ...
    @property
    def bad_4_percent(self) -> float | None: ...
    @property
    def bad_2_all_percent(self) -> float | None: ...
    @property
    def epe_px(self) -> float | None: ...
    @property
    def density_percent(self) -> float | None: ...
    @property
    def rmse_mm(self) -> float | None: ...
    @property
    def rmse_before_icp_mm(self) -> float | None: ...
    @property
    def rmse_approximate_mm(self) -> float | None: ...
    @property
    def rmse_approximate_before_icp_mm(self) -> float | None: ...
    @property
    def points(self) -> int | None: ...
    @property
    def seconds(self) -> float | None: ...
    def to_dict(self) -> dict[str, Any]: ...

def reconstruct(
    rig: Rig | str | PathLike[str],
    left: _U8,
    right: _U8,
    left_mask: _Bool | _U8 | None = None,
    right_mask: _Bool | _U8 | None = None,
    matcher: str | None = None,
    *,
    preset: str | None = None,
    config: str | PathLike[str] | dict[str, Any] | None = None,
    out: _Path | None = None,
    depth_range_m: tuple[float, float] | None = None,
    working_depth_m: float | None = None,
    exact: bool | None = None,
    triangulation: str | None = None,
    mesh: bool | None = None,
    poisson: bool | None = None,
    mask_ranges: bool | None = None,
    model: str | None = None,
    head: str | PathLike[str] | None = None,
    backend: str | None = None,
    aggregate: str | None = None,
    mask: str | None = None,
    texture: str | None = None,
    match_on: str | None = None,
    unet_model: str | PathLike[str] | None = None,
    restore_model: str | PathLike[str] | None = None,
    net_backend: str | None = None,
    **settings: Any,
) -> Reconstruction:
    """Reconstructs a raw stereo pair of `rig` (a Rig, a rig JSON path or a built-in name), as
    `uw-recon reconstruct` does. `left`/`right`: uint8 (H, W, 3) or (H, W); masks: non-zero =
    target; masks given are used unless `mask` says otherwise. The stages come from one
    configuration: `preset` ("fast", "balanced", "quality"), then `config` (a TOML file or a
    dict in the config's shape), then the keyword settings (None: not given); see
    `pipeline_config`. With `out`, also writes the output files (cloud.ply, mesh.ply/.obj/.glb,
    disparity.pfm/.png, summary.json). Where the rig's central approximation exceeds its bound
    (0.5 % of depth) over the depth range and the points are triangulated with it, a
    `UserWarning` says so (use `exact=True`); `summary_json`'s `approximation` holds the check.
    """

def pipeline_config(
    preset: str | None = None,
    config: str | PathLike[str] | dict[str, Any] | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """The configuration `reconstruct` would run with these arguments (resolved, as
    `uw-recon reconstruct --print-config --json` prints it)."""

def pipeline_presets() -> list[tuple[str, str]]:
    """The named presets: (name, what it is for)."""

def load_scene_dir(path: _Path) -> SceneDir:
    """Reads a `uw-recon synth scene` folder."""

def score(
    result: Reconstruction,
    truth_disparity: _F32 | None = None,
    truth_mesh: Mesh | None = None,
) -> Scores:
    """Scores a `reconstruct` result: disparity metrics against `truth_disparity` (within the
    result's `truth_mask`, else its rectified mask), point-to-plane ICP shape RMSE against
    `truth_mesh`."""

# ---- end pipeline --------------------------------------------------------------------------------

# ---- eval (crates/uw-py/src/eval.rs) ----------------------------------------------------------

@final
class IcpResult:
    """`icp_point_to_plane` output."""

    @property
    def target_from_source(self) -> _F64:
        """4x4 rigid transform of the points onto the mesh."""
    @property
    def rmse_m(self) -> float:
        """Inlier RMS distance after ICP."""
    @property
    def rmse_before_m(self) -> float: ...
    @property
    def inliers(self) -> int: ...
    @property
    def inliers_before(self) -> int: ...
    @property
    def iterations(self) -> int: ...
    @property
    def converged(self) -> bool: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class ShapeMetrics:
    """`shape_metrics` output: report figures in millimetres."""

    @property
    def rmse_mm(self) -> float: ...
    @property
    def rmse_before_icp_mm(self) -> float: ...
    @property
    def points(self) -> int: ...
    @property
    def inliers(self) -> int: ...
    @property
    def iterations(self) -> int: ...
    @property
    def converged(self) -> bool: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class MiddleburyCalib:
    """A Middlebury calib.txt; `baseline_mm` as in the file (`MiddleburyPair.baseline_m`: metres)."""

    @property
    def cam0(self) -> _F64: ...
    @property
    def cam1(self) -> _F64: ...
    @property
    def doffs(self) -> float: ...
    @property
    def baseline_mm(self) -> float: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def ndisp(self) -> int: ...
    @property
    def isint(self) -> bool | None: ...
    @property
    def vmin(self) -> float | None: ...
    @property
    def vmax(self) -> float | None: ...
    @property
    def dyavg(self) -> float | None: ...
    @property
    def dymax(self) -> float | None: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class MiddleburyPair:
    """`load_middlebury` output. Depth in metres: baseline_m * focal_px / (disparity + calib.doffs)."""

    @property
    def left(self) -> _U8: ...
    @property
    def right(self) -> _U8: ...
    @property
    def disparity(self) -> _F32 | None:
        """inf where unknown."""
    @property
    def mask(self) -> _U8 | None:
        """mask0nocc.png: 255 non-occluded, 128 occluded, 0 no truth."""
    @property
    def calib(self) -> MiddleburyCalib: ...
    @property
    def focal_px(self) -> float: ...
    @property
    def baseline_m(self) -> float: ...
    def to_dict(self) -> dict[str, Any]: ...

def icp_point_to_plane(
    points: _F64,
    mesh_positions: _F64,
    mesh_triangles: _U32,
    *,
    max_iterations: int | None = None,
    max_correspondence_m: float | None = None,
    trim_fraction: float | None = None,
    tolerance_m: float | None = None,
    relative_rmse: float | None = None,
    initial_target_from_source: _F64 | None = None,
) -> IcpResult:
    """Point-to-plane ICP of `points` (N, 3) onto a triangle mesh (V, 3) / (M, 3) uint32.

    Exact point-to-triangle distances (BVH), pairs farther than `max_correspondence_m` (default
    0.02 m) rejected and the worst `trim_fraction` (default 0.05) trimmed; stops when a step
    moves points by less than `tolerance_m` (default 1e-7 m) or changes the RMSE by at most
    `relative_rmse` of it (default 1e-6), or after `max_iterations` (default 50; 0 only
    evaluates). `initial_target_from_source`: 4x4 rigid start pose (default identity). Raises
    InvalidParameterError for bad shapes or options and NumericalError when fewer than 6 points
    are near the mesh.
    """

def shape_metrics(
    points: _F64,
    mesh_positions: _F64,
    mesh_triangles: _U32,
    *,
    max_iterations: int | None = None,
    max_correspondence_m: float | None = None,
    trim_fraction: float | None = None,
    tolerance_m: float | None = None,
    relative_rmse: float | None = None,
    initial_target_from_source: _F64 | None = None,
) -> ShapeMetrics:
    """RMSE (mm) of `points` to the ground-truth mesh after ICP, as the paper reports it; same
    arguments as `icp_point_to_plane`."""

def load_middlebury(dir: _Path) -> MiddleburyPair:
    """Loads a Middlebury 2014/2021/MiddEval3 folder (calib.txt, im0.png, im1.png, optional
    disp0.pfm or disp0GT.pfm, optional mask0nocc.png). A missing file raises OSError; bad
    content FormatError naming the file and the key."""

# ---- end eval ---------------------------------------------------------------------------------

# --- metrics and PFM (uw_core::stereo::metrics, uw_core::pfm) -------------------------------------

@final
class DisparityMetrics:
    """`disparity_metrics` output (the names of every uw JSON summary)."""

    @property
    def bad_0_5_percent(self) -> float: ...
    @property
    def bad_1_percent(self) -> float: ...
    @property
    def bad_2_percent(self) -> float: ...
    @property
    def bad_4_percent(self) -> float: ...
    @property
    def bad_2_all_percent(self) -> float: ...
    @property
    def epe_px(self) -> float: ...
    @property
    def density_percent(self) -> float: ...
    @property
    def gt_pixels(self) -> int: ...
    @property
    def evaluated_pixels(self) -> int: ...
    def to_dict(self) -> dict[str, Any]: ...

def disparity_metrics(estimate: _F32, truth: _F32, mask: _U8 | None = None) -> DisparityMetrics:
    """Middlebury-style scores (invalid = non-finite); errors are over pixels where both maps
    are finite (inside the mask)."""

def read_pfm(path: _Path) -> _F32:
    """Reads a grey PFM as a float32 (H, W) array, top row first."""

def write_pfm(path: _Path, image: _F32) -> None:
    """Writes a float32 (H, W) array as a grey little-endian PFM."""

# --- training data generators (h/data: uw_sim::datagen, uw_sim::random) ------------------------
# Seed splits (disjoint; generators refuse seeds of another split): test 0-99, demo 100-9999,
# evaluation 10000-999999 (the suite), train 1000000-1999999, validation 2000000-2999999.

def split_range(split: str) -> tuple[int, int]:
    """(first, end) seeds of a split: "train", "validation", "evaluation", "test" or "demo"."""

def split_seeds(split: str, start: int, count: int) -> list[int]:
    """`count` consecutive seeds of a split from its `start`-th; InvalidParameterError beyond it."""

def split_of_seed(seed: int) -> str | None:
    """The split a seed belongs to (None beyond all of them)."""

def random_scene_spec(
    split: str, seed: int, config: SceneConfig | None = None, rig: str | Rig | None = None
) -> str:
    """The random scene of `seed` (checked against `split`) as SceneSpec JSON."""

@final
class SceneConfig:
    """Ranges and frequencies of random training scenes (uw_sim::random::RandomSceneConfig).

    kind_weights keys: board, fish, head, seabed, blob, terrain, screen; bubble_weights keys:
    none, little-near, little-far, much-near, much-far (missing keys weigh 0). texture_images:
    PNG files picked with probability image_texture. turbidity multiplies the default water's
    attenuation (and, by its square root, backscatter and forward scatter), log-uniform."""

    def __new__(
        cls,
        size: tuple[int, int] = ...,  # default (320, 240)
        supersample: int = 2,
        depth_m: tuple[float, float] = ...,  # default (0.35, 1.0)
        kind_weights: dict[str, float] | None = None,
        pattern_on: float = 0.7,
        bubble_weights: dict[str, float] | None = None,
        bubble_amount: tuple[float, float] = ...,  # default (0.5, 1.5)
        clutter: float = 0.6,
        texture_images: Sequence[str | PathLike[str]] = ...,  # default ()
        image_texture: float = 0.3,
        turbidity: tuple[float, float] = ...,  # default (0.5, 2.5)
        caustics: tuple[float, float] = ...,  # default (0.0, 1.2)
    ) -> SceneConfig: ...
    @staticmethod
    def stereo() -> SceneConfig:
        """Every target kind, pattern on 70 %, every bubble preset (the default)."""
    @staticmethod
    def segmentation() -> SceneConfig:
        """Bodies (fish, head, blob, board, terrain) before clutter lit by the same pattern."""
    @staticmethod
    def restoration() -> SceneConfig:
        """Pattern on 85 %, bubbles in 80 % of the scenes, screens and bodies."""
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> SceneConfig: ...
    @property
    def size(self) -> tuple[int, int]: ...

@final
class Augment:
    """MC-CNN patch augmentation: common rotation (± degrees), scale and horizontal-scale ranges,
    ± shear, ± brightness and contrast factor (1/c..c) of the normalised values; `d_*` is the
    extra variation of the right patches (d_vtrans in pixels)."""

    def __new__(
        cls,
        rotate_deg: float = 0.0,
        scale: tuple[float, float] = ...,  # default (1.0, 1.0)
        hscale: tuple[float, float] = ...,  # default (1.0, 1.0)
        hshear: float = 0.0,
        brightness: float = 0.0,
        contrast: float = 1.0,
        d_rotate_deg: float = 0.0,
        d_scale: float = 1.0,
        d_hscale: float = 1.0,
        d_hshear: float = 0.0,
        d_vtrans: float = 0.0,
        d_brightness: float = 0.0,
        d_contrast: float = 1.0,
    ) -> Augment: ...
    @staticmethod
    def mc_cnn_middlebury() -> Augment:
        """Zbontar & LeCun's MC-CNN-fast Middlebury values."""
    def to_json(self) -> str: ...

@final
class TripletBatch:
    """B MC-CNN triplets; patches (B, 1, P, P) float32 cover offsets -(P-1)//2 ..= P//2;
    negative (B*k, 1, P, P) and neg_offset (B*k,) with k negatives per triplet (triplet-major)."""

    patch_size: int
    left: npt.NDArray[np.float32]
    positive: npt.NDArray[np.float32]
    negative: npt.NDArray[np.float32]
    disparity: npt.NDArray[np.float32]
    pos_offset: npt.NDArray[np.float32]
    neg_offset: npt.NDArray[np.float32]
    scene: npt.NDArray[np.uint32]
    x: npt.NDArray[np.uint32]
    y: npt.NDArray[np.uint32]
    def __len__(self) -> int: ...

@final
class StereoPair:
    """One scene of a StereoSet, rectified: RGB (H, W, 3) uint8, normalised grey (H, W) float32,
    disparity x - x' and vertical offset y' - y (float32, inf without truth), target mask and
    non-occlusion mask (bool), bubble coverage of the left view (float32, 0..1)."""

    seed: int
    spec_json: str
    left: npt.NDArray[np.uint8]
    right: npt.NDArray[np.uint8]
    left_grey: npt.NDArray[np.float32]
    right_grey: npt.NDArray[np.float32]
    disparity: npt.NDArray[np.float32]
    vertical_offset: npt.NDArray[np.float32]
    mask: npt.NDArray[np.bool_]
    nonocc: npt.NDArray[np.bool_]
    bubble_alpha: npt.NDArray[np.float32]

@final
class StereoSet:
    """Random scenes rendered once (all seeds in `split`, others refused) for stereo training.

    normalize: "image" (zero mean, unit variance per image, MC-CNN) or "unit" (0..1).
    cache: a folder keeping the rendered scenes (seeds there are read back bit-identical, the
    others rendered and written; a folder of other settings is refused)."""

    def __new__(
        cls,
        split: str,
        seeds: Sequence[int],
        config: SceneConfig | None = None,
        rig: str | Rig | None = None,
        normalize: str = "image",
        cache: str | PathLike[str] | None = None,
    ) -> StereoSet: ...
    @property
    def cache_stats(self) -> dict[str, int] | None: ...
    def __len__(self) -> int: ...
    @property
    def split(self) -> str: ...
    @property
    def seeds(self) -> list[int]: ...
    @property
    def config(self) -> SceneConfig: ...
    def pair(self, index: int) -> StereoPair: ...
    def sample_triplets(
        self,
        batch_size: int,
        seed: int,
        patch_size: int = 11,
        neg_low: float = 1.5,
        neg_high: float = 6.0,
        pos_max: float = 0.5,
        subpixel: bool = False,
        vertical_offset: bool = True,
        target_only: bool = False,
        augment: Augment | str | None = None,
        negatives: int = 1,
    ) -> TripletBatch:
        """Triplets deterministic for `seed`: reference at a visible left pixel with truth,
        positive within pos_max px of the true match, negative neg_low..neg_high px from it on
        either side along the epipolar line. augment: an Augment, "mc-cnn" or None.
        negatives: k per triplet (the first as with k = 1; the rest for hard-negative mining)."""

@final
class ImageBatch:
    """Left views of random scenes: images / clean / no_bubbles (B, H, W, 3) uint8, masks (B, H, W)
    bool, bubble_alpha (B, H, W) float32 in 0..1 (threshold it for an inpainting mask); right
    (B, H, W, 3) uint8: the degraded right views in the same frame (a stereo cue)."""

    seeds: list[int]
    specs: list[str]
    frame: str
    images: npt.NDArray[np.uint8]
    right: npt.NDArray[np.uint8]
    clean: npt.NDArray[np.uint8]
    no_bubbles: npt.NDArray[np.uint8] | None
    masks: npt.NDArray[np.bool_]
    bubble_alpha: npt.NDArray[np.float32]
    def __len__(self) -> int: ...

def render_images(
    split: str,
    seeds: Sequence[int],
    config: SceneConfig | None = None,
    rig: str | Rig | None = None,
    frame: str = "rectified",
    without_bubbles: bool = False,
) -> ImageBatch:
    """Renders the left views of random scenes (segmentation: images + masks; restoration: images,
    clean textures (no pattern, no bubbles; same geometry, light, noise), bubble coverage)."""

# --- end training data generators ---------------------------------------------------------------
def process_recording_json(
    input: str | PathLike[str],
    output: str | PathLike[str] | None = None,
    *,
    first_pair: int = 0,
    max_pairs: int | None = None,
    score: bool = True,
    rig: str | PathLike[str] | None = None,
    preset: str | None = None,
    config: str | PathLike[str] | dict[str, Any] | None = None,
    **settings: Any,
) -> str:
    """Processes pairs first_pair..first_pair+max_pairs of an MCAP recording (as `uw-recon
    process`, through the pipeline `preset`, `config` and the keyword settings describe, as
    `reconstruct` takes them); writes their results to `output` (MCAP) and returns the summary
    as JSON text (`frames_read`, `pairs`, `processed`, `failed`, `pairs_per_second`, `rmse_mm`,
    `config`, `frames`; `stopped` and `stopped_at` say why and at which pair a lost device
    stopped the run, `null` if it ran to the end)."""

@final
class SequenceSummary:
    """What `synth_sequence` wrote."""

    @property
    def path(self) -> str: ...
    @property
    def frames(self) -> int: ...
    @property
    def dropped_left(self) -> int: ...
    @property
    def dropped_right(self) -> int: ...
    @property
    def messages(self) -> int: ...
    @property
    def bytes(self) -> int: ...
    @property
    def render_seconds(self) -> float: ...
    @property
    def seconds(self) -> float: ...
    def to_dict(self) -> dict[str, Any]: ...

def synth_sequence(
    out: str | PathLike[str],
    frames: int,
    *,
    size: tuple[int, int] = ...,
    fps: float = 30.0,
    seed: int = 0,
    depth_m: float = 0.6,
    jitter_ms: float = 1.0,
    drop_probability: float = 0.02,
    supersample: int = 2,
    rig: str = "housing",
) -> SequenceSummary:
    """Renders a swimming fish into an MCAP recording (as `uw-recon synth sequence`); returns
    what it wrote."""
