"""Type stubs for the native module `uwcore._uwcore`."""

from os import PathLike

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

# --- geometry3d: triangulation, point clouds, meshes, export ------------------------------------

def triangulate_disparity(
    disparity: npt.NDArray[np.float32],
    calibration: StereoCalibration,
    *,
    alpha: float = 0.0,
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
    *,
    alpha: float = 0.0,
    mask: npt.NDArray[np.uint8] | None = None,
    max_edge_depth_ratio: float = 0.05,
    max_edge_px: float = 3.0,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.uint32], npt.NDArray[np.float32]]:
    """2.5-D Delaunay mesh of a disparity map: (vertices (N, 3), triangles (M, 3), uvs (N, 2))."""

def poisson_reconstruct(
    points: npt.NDArray[np.float64],
    normals: npt.NDArray[np.float64],
    *,
    resolution: int = 64,
    screening: float = 4.0,
    trim_distance_cells: float = 3.0,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.uint32], npt.NDArray[np.float64]]:
    """Screened Poisson surface of oriented points: (vertices, triangles, vertex normals)."""

def write_ply(
    path: str | PathLike[str],
    points: npt.NDArray[np.float64],
    *,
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
    *,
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
    *,
    normals: npt.NDArray[np.float64] | None = None,
    colors: npt.NDArray[np.uint8] | None = None,
    uvs: npt.NDArray[np.float32] | None = None,
    texture: npt.NDArray[np.uint8] | None = None,
) -> list[PathLike[str]]:
    """Writes an OBJ mesh (+ .mtl and .png with a texture); returns the written paths."""

# --- end geometry3d -----------------------------------------------------------------------------
