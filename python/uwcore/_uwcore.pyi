"""Type stubs for the native module."""

__version__: str

# --- calib (uw_core::calib::zhang / stereo) -------------------------------------------------
from typing import Any, Optional, Sequence

import numpy as np
import numpy.typing as npt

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
