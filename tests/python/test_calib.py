"""Tests of uwcore.calibrate_camera / calibrate_stereo on synthetic corners (no images)."""

import numpy as np
import pytest

import uwcore

FX, FY, CX, CY = 520.0, 523.0, 322.5, 236.0
DIST = np.array([-0.18, 0.06, 0.0008, -0.0005, -0.01])


def board(cols: int = 9, rows: int = 6, sq: float = 0.025) -> np.ndarray:
    return np.array([[c * sq, r * sq, 0.0] for r in range(rows) for c in range(cols)])


def rodrigues(w: np.ndarray) -> np.ndarray:
    t = np.linalg.norm(w)
    if t < 1e-12:
        return np.eye(3)
    k = w / t
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(t) * kx + (1 - np.cos(t)) * kx @ kx


def project(p_cam: np.ndarray, fx=FX, fy=FY, cx=CX, cy=CY, d=DIST) -> np.ndarray:
    a, b = p_cam[:, 0] / p_cam[:, 2], p_cam[:, 1] / p_cam[:, 2]
    k1, k2, p1, p2, k3 = d
    r2 = a * a + b * b
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    ad = a * rad + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
    bd = b * rad + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
    return np.stack([fx * ad + cx, fy * bd + cy], axis=1)


def poses(n: int, rng: np.random.Generator, cams=None):
    """Board poses (R, t) in the reference camera that keep the board inside every camera
    (default: the reference camera alone)."""
    if cams is None:
        cams = ((np.eye(3), np.zeros(3)),)
    obj = board()
    centre = np.array([0.1, 0.0625, 0.0])
    out = []
    while len(out) < n:
        rot = rodrigues(rng.uniform([-0.8, -0.8, -0.5], [0.8, 0.8, 0.5]))
        z = rng.uniform(0.22, 0.45)
        pos = np.array([rng.uniform(-0.5, 0.5) * z, rng.uniform(-0.4, 0.4) * z, z])
        t = pos - rot @ centre
        ok = True
        for rc, tc in cams:
            px = project((obj @ rot.T + t) @ rc.T + tc)
            ok &= bool(
                np.all((px[:, 0] > 8) & (px[:, 0] < 631) & (px[:, 1] > 8) & (px[:, 1] < 471))
            )
        if ok:
            out.append((rot, t))
    return out


def test_mono_recovers_intrinsics_and_reports_a_missing_view() -> None:
    # Property: 0.1 px noise, 12 views (one None = not detected) -> fx, fy, cx, cy within 0.5 %,
    # RMS near sqrt(2)*0.1 px, and the None view is not among the used views.
    rng = np.random.default_rng(1)
    obj = board()
    views = [project(obj @ r.T + t) + rng.normal(0, 0.1, (54, 2)) for r, t in poses(12, rng)]
    views[4] = None
    res = uwcore.calibrate_camera(obj, views, (640, 480))
    cam = res.camera
    for key, got, true in [
        ("fx", cam.fx, FX),
        ("fy", cam.fy, FY),
        ("cx", cam.cx, CX),
        ("cy", cam.cy, CY),
    ]:
        assert abs(got / true - 1) < 0.005, (key, got)
    assert cam.k_matrix().shape == (3, 3)
    assert len(cam.distortion) == 5
    assert 0.11 < res.rms_px < 0.17
    assert 4 not in res.views and len(res.views) == 11
    assert res.cam_from_board.shape == (11, 4, 4)
    assert np.allclose(res.cam_from_board[:, 3], [0, 0, 0, 1])


def test_stereo_recovers_opencv_style_r_and_t() -> None:
    # Property: exact corners -> right_from_left = OpenCV R, T (x_right = R x_left + T) within 1e-7 and baseline within
    # 1e-7 m; depth_m is the median board distance within 1 mm.
    rng = np.random.default_rng(2)
    r_true = rodrigues(np.array([0.01, -0.05, 0.004]))
    t_true = np.array([-0.12, 0.002, 0.003])
    ps = poses(8, rng, cams=((np.eye(3), np.zeros(3)), (r_true, t_true)))
    obj = board()
    left = [project(obj @ r.T + t) for r, t in ps]
    right = [project((obj @ r.T + t) @ r_true.T + t_true) for r, t in ps]
    res = uwcore.calibrate_stereo(obj, left, right, (640, 480))
    assert np.abs(res.right_from_left[:3, :3] - r_true).max() < 1e-7
    assert np.abs(res.right_from_left[:3, 3] - t_true).max() < 1e-7
    assert np.allclose(res.left_from_right @ res.right_from_left, np.eye(4), atol=1e-12)
    assert abs(res.baseline_m - np.linalg.norm(t_true)) < 1e-7
    depths = sorted((r @ np.array([0.1, 0.0625, 0.0]) + t)[2] for r, t in ps)
    assert res.depth_m is not None and abs(res.depth_m - 0.5 * (depths[3] + depths[4])) < 1e-3
    assert res.calibration.depth_m == res.depth_m
    assert res.rms_px < 1e-6


def test_bad_shapes_raise_value_error_naming_the_argument() -> None:
    # Property: a view with the wrong number of points raises ValueError naming it.
    obj = board()
    with pytest.raises(ValueError, match=r"image_points_per_view\[1\]"):
        uwcore.calibrate_camera(obj, [np.zeros((54, 2)), np.zeros((53, 2))], (640, 480))
