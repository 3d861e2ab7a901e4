"""Tests of the rectification and remap bindings (uwcore.stereo_rectify, remap, rectify_pair)."""

import numpy as np
import pytest

import uwcore


def _rot(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rot_z @ rot_y @ rot_x


def _calib() -> dict:
    cam = {
        "width": 320,
        "height": 240,
        "fx": 300.0,
        "fy": 300.0,
        "cx": 159.5,
        "cy": 119.5,
        "distortion": {"k1": -0.1, "k2": 0.02, "p1": 0.0, "p2": 0.0, "k3": 0.0},
    }
    right = dict(cam, fx=305.0, fy=304.0, cx=161.0)
    return {
        "depth_m": None,
        "left": cam,
        "right": right,
        "left_from_right": {
            "rotation": _rot(0.01, -0.05, 0.005).tolist(),
            "translation_m": [0.1, 0.003, -0.002],
        },
    }


def _project(cam: dict, pts: np.ndarray) -> np.ndarray:
    """OpenCV pinhole + radial distortion (k1, k2) projection of (n, 3) camera-frame points."""
    a, b = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
    d = cam["distortion"]
    r2 = a * a + b * b
    rad = 1 + d["k1"] * r2 + d["k2"] * r2 * r2
    return np.stack([cam["fx"] * a * rad + cam["cx"], cam["fy"] * b * rad + cam["cy"]], axis=1)


def test_true_correspondences_share_rows_and_q_gives_depth() -> None:
    # Property: exact projections of 3D points, rectified, have |v_l - v_r| < 1e-6 px, and Q maps
    # (u, v, d) back to the point in the rectified left frame (1e-8 relative).
    c = _calib()
    r = uwcore.stereo_rectify(c, maps=False)
    rot = np.array(c["left_from_right"]["rotation"])
    t = np.array(c["left_from_right"]["translation_m"])
    rng = np.random.default_rng(1)
    z = rng.uniform(0.5, 3.0, 100)
    pts = np.stack([rng.uniform(-0.3, 0.3, 100) * z, rng.uniform(-0.2, 0.2, 100) * z, z], axis=1)
    pl = _project(c["left"], pts)
    pr = _project(c["right"], (pts - t) @ rot)  # right_from_left: R^T (X - t)
    ql = uwcore.rectify_points(c, "left", pl)
    qr = uwcore.rectify_points(c, "right", pr)
    assert np.abs(ql[:, 1] - qr[:, 1]).max() < 1e-6
    d = ql[:, 0] - qr[:, 0]
    h = np.column_stack([ql, d, np.ones(len(d))]) @ r.q.T
    x_rect = pts @ r.rect_from_left.T
    assert np.allclose(h[:, :3] / h[:, 3:], x_rect, rtol=1e-8)
    for m in (r.rect_from_left, r.rect_from_right):
        assert np.allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert r.left_map_x is None


def test_rectify_points_round_trips() -> None:
    # Property: unrectify(rectify(p)) = p within 1e-6 px.
    c = _calib()
    p = np.array([[0.0, 0.0], [319.0, 239.0], [100.5, 50.25], [300.0, 10.0]])
    q = uwcore.rectify_points(c, "right", p)
    back = uwcore.rectify_points(c, "right", q, inverse=True)
    assert np.abs(back - p).max() < 1e-6


def test_remap_integer_shift_matches_slicing_and_dtypes_agree() -> None:
    # Property: an integer shift copies pixels exactly (zero border); uint16 and RGB results agree
    # with the uint8 one channel-wise (RGB exactly, uint16 of g*257 within 1/257 level).
    rng = np.random.default_rng(2)
    g = rng.integers(0, 256, (60, 80), dtype=np.uint8)
    yy, xx = np.mgrid[0:60, 0:80].astype(np.float32)
    out = uwcore.remap(g, xx + 2, yy - 1)
    want = np.zeros_like(g)
    want[1:, :-2] = g[:-1, 2:]
    assert out.dtype == np.uint8 and np.array_equal(out, want)
    mx, my = xx * 0.9 + 3.3, yy * 0.8 + 0.4 * xx / 80 + 5.7
    o8 = uwcore.remap(g, mx, my)
    rgb = np.dstack([g, 255 - g, g // 2])
    orgb = uwcore.remap(rgb, mx, my)
    assert orgb.shape == (60, 80, 3)
    assert np.array_equal(orgb[..., 0], o8) and np.array_equal(
        orgb[..., 1], uwcore.remap(255 - g, mx, my)
    )
    o16 = uwcore.remap(g.astype(np.uint16) * 257, mx, my)
    assert o16.dtype == np.uint16 and np.abs(o16 / 257.0 - o8).max() <= 1.0
    # A non-contiguous view gives the same result as its copy.
    assert np.array_equal(
        uwcore.remap(rgb[:, :, 1], mx, my), uwcore.remap(np.ascontiguousarray(rgb[:, :, 1]), mx, my)
    )


def test_remap_of_smooth_float_image_matches_analytic() -> None:
    # Property: float32 remap of a smooth function by an affine map is within 0.35 of the function
    # at the mapped points (bilinear error h^2/8 |f''| plus 1/256 px position quantisation).
    yy, xx = np.mgrid[0:120, 0:160].astype(np.float64)
    f = lambda x, y: 128 + 90 * np.sin(0.11 * x + 0.05 * y) * np.cos(0.07 * y)  # noqa: E731
    src = f(xx, yy).astype(np.float32)
    v, u = np.mgrid[0:100, 0:120].astype(np.float64)
    mx, my = 0.8 * u + 0.1 * v + 5.3, -0.05 * u + 0.9 * v + 8.0
    out = uwcore.remap(src, mx.astype(np.float32), my.astype(np.float32))
    assert np.abs(out - f(mx, my)).max() < 0.35


def test_rectify_pair_and_errors() -> None:
    # Property: rectify_pair equals remap with the returned maps; a size mismatch and a bad dtype
    # raise ValueError naming the sizes / the dtype.
    c = _calib()
    r = uwcore.stereo_rectify(c)
    rng = np.random.default_rng(3)
    left = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    pair = uwcore.rectify_pair(c, left, right)
    assert (
        r.left_map_x is not None
        and r.left_map_y is not None
        and r.right_map_x is not None
        and r.right_map_y is not None
    )
    assert np.array_equal(pair.rectified_left, uwcore.remap(left, r.left_map_x, r.left_map_y))
    assert np.array_equal(pair.rectified_right, uwcore.remap(right, r.right_map_x, r.right_map_y))
    with pytest.raises(ValueError, match="640x480.*320x240"):
        uwcore.rectify_pair(c, left, np.zeros((480, 640), np.uint8))
    with pytest.raises(ValueError, match="uint8, uint16 or float32"):
        uwcore.remap(np.zeros((4, 4), np.int32), r.left_map_x, r.left_map_y)
    with pytest.raises(ValueError, match="alpha"):
        uwcore.stereo_rectify(c, alpha=2.0)
