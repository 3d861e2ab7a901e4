"""Synthetic calibration views through the Python binding."""

import numpy as np
import pytest

import uwcore


def test_render_calib_view_is_deterministic_and_corners_match_the_image() -> None:
    # Property: same arguments give the same bytes; a clean in-air view has all 54 corners inside
    # the image, and 2.5 px diagonally around each true corner the intensities form a checker
    # (diagonal pixels agree within 40 grey levels, neighbours differ by more than 120).
    v = uwcore.render_calib_view("housing", index=0, in_air=True, clean=True, supersample=2)
    v2 = uwcore.render_calib_view("housing", index=0, in_air=True, clean=True, supersample=2)
    img, corners, pose = v.image, v.corners_px, v.cam_from_board
    img2, corners2 = v2.image, v2.corners_px
    assert img.dtype == np.uint8 and img.shape == (256, 320)
    assert np.array_equal(img, img2) and np.array_equal(corners, corners2)
    assert corners.shape == (54, 2) and np.isfinite(corners).all()
    assert pose.shape == (4, 4) and abs(np.linalg.det(pose[:3, :3]) - 1.0) < 1e-9
    for u, v in corners:
        q = [
            float(img[int(round(v + dy)), int(round(u + dx))])
            for dx, dy in [(-2.5, -2.5), (2.5, -2.5), (-2.5, 2.5), (2.5, 2.5)]
        ]
        assert abs(q[0] - q[3]) < 40 and abs(q[1] - q[2]) < 40, q
        assert abs(q[0] - q[1]) > 120, q


def test_partial_view_has_nan_corners_and_bad_camera_is_an_error() -> None:
    # Property: view 4 (every 5th view is partial, 35-90 % of the corners in the left image)
    # reports some corners as NaN rows, all of
    # them either both-NaN or both-finite; an unknown camera name raises InvalidParameterError.
    corners = uwcore.render_calib_view("housing", index=4, camera="left", supersample=1).corners_px
    nan_rows = np.isnan(corners).any(axis=1)
    assert 0 < nan_rows.sum() < 54
    assert (np.isnan(corners).all(axis=1) == nan_rows).all()
    with pytest.raises(uwcore.InvalidParameterError, match="camera"):
        uwcore.render_calib_view("housing", camera="middle")
    with pytest.raises(uwcore.InvalidParameterError, match="neither a built-in rig"):
        uwcore.render_calib_view("no-such-rig")
