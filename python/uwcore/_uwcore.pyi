"""Type stubs for the native module."""

__version__: str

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
    """

def remap(img: _npt.NDArray[_Any], map_x: _npt.NDArray[_np.float32], map_y: _npt.NDArray[_np.float32]) -> _npt.NDArray[_Any]:
    """Bilinear remap with a zero border, like cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR).

    `img`: uint8, uint16 or float32, shape (h, w) or (h, w, c) with c <= 4. Output has the maps'
    shape (plus the channels) and the input dtype. Runs without the GIL on all cores.
    """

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
