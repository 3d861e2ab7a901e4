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
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Census + semi-global matching on a rectified grey pair -> (disparity, confidence); inf = invalid."""
