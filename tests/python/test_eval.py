"""Tests of the evaluation bindings: ICP shape metrics and Middlebury folders."""

import numpy as np
import pytest

import uwcore
from pngs import write_png


def bumpy_mesh(n=40):
    """A curved, bumpy height field over 0.2 m x 0.2 m at z ~ 0.6 m: fixes all 6 DOF."""
    x, y = np.meshgrid(np.linspace(-0.1, 0.1, n), np.linspace(-0.1, 0.1, n))
    z = 0.6 + 0.01 * np.sin(40 * x) * np.cos(30 * y) + 0.5 * (x**2 + 2 * y**2)
    pos = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    v = (np.arange(n - 1)[None, :] + n * np.arange(n - 1)[:, None]).ravel()
    tris = np.concatenate(
        [np.stack([v, v + 1, v + n + 1], 1), np.stack([v, v + n + 1, v + n], 1)]
    ).astype(np.uint32)
    return pos, tris


def sample(pos, tris, count, seed):
    rng = np.random.default_rng(seed)
    t = pos[tris[rng.integers(0, len(tris), count)]]
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    p = t[:, 0] + (t[:, 1] - t[:, 0]) * u[:, None] + (t[:, 2] - t[:, 0]) * v[:, None]
    return p[(np.abs(p[:, 0]) < 0.085) & (np.abs(p[:, 1]) < 0.085)]


def rigid(angle_deg, axis, shift, centre):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(angle_deg)
    r = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = centre + np.asarray(shift) - r @ centre
    return m


def test_icp_recovers_a_known_rigid_offset():
    # Property: points on the mesh moved by 1.5 deg + (3, -2, 4) mm are brought back: the
    # returned 4x4 equals the true target_from_source to 1e-6, RMSE after < 1e-6 m, before > 1 mm.
    pos, tris = bumpy_mesh()
    truth = rigid(1.5, [0.3, -0.5, 0.8], [0.003, -0.002, 0.004], np.array([0, 0, 0.61]))
    p = sample(pos, tris, 3000, 1)
    src = (np.linalg.inv(truth) @ np.c_[p, np.ones(len(p))].T).T[:, :3]
    r = uwcore.icp_point_to_plane(
        src, pos, tris, trim_fraction=0.0, tolerance_m=1e-10, relative_rmse=0.0
    )
    assert r.target_from_source.shape == (4, 4)
    assert np.abs(r.target_from_source - truth).max() < 1e-6
    assert r.converged and r.rmse_m < 1e-6 and r.rmse_before_m > 1e-3
    assert r.inliers == len(src)
    # Starting at the truth, no iteration is needed to reach the same RMSE.
    r0 = uwcore.icp_point_to_plane(
        src, pos, tris, max_iterations=0, initial_target_from_source=truth
    )
    assert r0.iterations == 0 and r0.rmse_before_m < 1e-9


def test_shape_metrics_of_a_cloud_5_mm_off_a_plane():
    # Property: every point 5 mm above a plane gives rmse_before_icp_mm = 5 (1e-9) and
    # rmse_mm < 1e-6 after ICP (which removes the offset); the default trimming keeps 95 %.
    pos = np.array([[-1, -1, 0.5], [1, -1, 0.5], [1, 1, 0.5], [-1, 1, 0.5]], float)
    tris = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    rng = np.random.default_rng(4)
    pts = np.c_[rng.uniform(-0.2, 0.2, (500, 2)), np.full(500, 0.505)]
    s = uwcore.shape_metrics(pts, pos, tris)
    assert abs(s.rmse_before_icp_mm - 5.0) < 1e-9
    assert s.rmse_mm < 1e-6 and s.points == 500 and s.inliers == 475


def test_icp_bad_input_raises():
    # Property: wrong shapes and far-away clouds raise the documented exception classes.
    pos, tris = bumpy_mesh(5)
    with pytest.raises(uwcore.InvalidParameterError, match="points"):
        uwcore.icp_point_to_plane(np.zeros((4, 2)), pos, tris)
    with pytest.raises(uwcore.InvalidParameterError, match="trim_fraction"):
        uwcore.icp_point_to_plane(pos, pos, tris, trim_fraction=1.5)
    with pytest.raises(uwcore.InvalidParameterError, match="rigid"):
        uwcore.icp_point_to_plane(pos, pos, tris, initial_target_from_source=np.ones((4, 4)))
    with pytest.raises(uwcore.NumericalError, match="same frame"):
        uwcore.shape_metrics(pos + [0, 0, 5], pos, tris)


# --- Middlebury folders written byte by byte the way the dataset's files are --------------------


def write_pfm(path, disp):
    """Middlebury PFM: 'Pf', size, scale -1 (little-endian), rows bottom to top."""
    h, w = disp.shape
    path.write_bytes(f"Pf\n{w} {h}\n-1\n".encode() + np.flipud(disp).astype("<f4").tobytes())


CALIB = """cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
doffs=131.111
baseline=193.001
width=32
height=24
ndisp=28
isint=0
vmin=31
vmax=257
dyavg=0.918
dymax=1.516
"""


def middlebury_folder(tmp_path, calib=CALIB):
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (24, 32), dtype=np.uint8)  # grey on purpose: expanded to RGB
    disp = (40 + np.arange(24)[:, None] + 0.25 * np.arange(32)[None, :]).astype(np.float32)
    disp[0, 0] = np.inf
    mask = np.full((24, 32), 255, np.uint8)
    mask[:, :4] = 128
    (tmp_path / "calib.txt").write_text(calib)
    write_png(tmp_path / "im0.png", left)
    write_png(tmp_path / "im1.png", right)
    write_pfm(tmp_path / "disp0.pfm", disp)
    write_png(tmp_path / "mask0nocc.png", mask)
    return left, right, disp, mask


def test_load_middlebury_reads_every_file(tmp_path):
    # Property: images, disparity (top row first, inf kept), mask and every calib key come back
    # exactly; depth from the returned values is Middlebury's baseline*f/(d + doffs).
    left, right, disp, mask = middlebury_folder(tmp_path)
    m = uwcore.load_middlebury(tmp_path)
    assert np.array_equal(m.left, left)
    assert np.array_equal(m.right, np.repeat(right[:, :, None], 3, axis=2))
    assert m.disparity.dtype == np.float32 and np.array_equal(m.disparity, disp)
    assert np.array_equal(m.mask, mask)
    c = m.calib
    assert c.cam1[0, 2] == 1307.839 and c.doffs == 131.111 and c.baseline_mm == 193.001
    assert (c.width, c.height, c.ndisp, c.isint) == (32, 24, 28, False)
    assert (c.vmin, c.vmax, c.dyavg, c.dymax) == (31, 257, 0.918, 1.516)
    assert m.focal_px == 3997.684 and m.baseline_m == pytest.approx(0.193001, rel=1e-15)
    z = m.baseline_m * m.focal_px / (m.disparity[5, 5] + c.doffs)
    assert z == pytest.approx(0.193001 * 3997.684 / (disp[5, 5] + 131.111), rel=1e-12)


def test_load_middlebury_optional_files_and_errors(tmp_path):
    # Property: without disp0.pfm / mask0nocc.png those entries are None; a missing image is an
    # OSError naming it; a bad calib key is a FormatError naming file and key.
    middlebury_folder(tmp_path)
    (tmp_path / "disp0.pfm").unlink()
    (tmp_path / "mask0nocc.png").unlink()
    m = uwcore.load_middlebury(tmp_path)
    assert m.disparity is None and m.mask is None
    (tmp_path / "calib.txt").write_text(CALIB.replace("baseline=193.001\n", ""))
    with pytest.raises(uwcore.FormatError, match="calib.txt.*baseline"):
        uwcore.load_middlebury(tmp_path)
    (tmp_path / "calib.txt").write_text(CALIB.replace("width=32", "width=64"))
    with pytest.raises(uwcore.FormatError, match="im0.png.*width=64"):
        uwcore.load_middlebury(tmp_path)
    (tmp_path / "im1.png").unlink()
    (tmp_path / "calib.txt").write_text(CALIB)
    with pytest.raises(OSError, match="im1.png"):
        uwcore.load_middlebury(tmp_path)
