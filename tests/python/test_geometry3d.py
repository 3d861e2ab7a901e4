"""Triangulation, point-cloud filters, normals, 2.5-D mesh and PLY/GLB/OBJ export."""

import json
import struct
from pathlib import Path

import numpy as np
import pytest

import uwcore

RIGS = Path(__file__).resolve().parents[2] / "crates" / "uw-core" / "data" / "rigs"


def ideal_calibration() -> uwcore.StereoCalibration:
    cam = {
        "width": 64,
        "height": 48,
        "fx": 60.0,
        "fy": 60.0,
        "cx": 31.5,
        "cy": 23.5,
        "distortion": {"k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0, "k3": 0.0},
    }
    calib = {
        "depth_m": None,
        "left": cam,
        "right": cam,
        "left_from_right": {
            "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "translation_m": [0.1, 0.0, 0.0],
        },
    }
    rig = uwcore.Rig.from_json(
        json.dumps({"format": "uw-rig", "version": 1, "name": "t", "calibrations": [calib]})
    )
    return rig.calibration_for_depth(1.0)


def plane_disparity(z: float) -> np.ndarray:
    # f = 60 px, B = 0.1 m, identical cameras: d = f B / z.
    return np.full((48, 64), 60.0 * 0.1 / z, dtype=np.float32)


def test_disparity_of_a_plane_triangulates_to_its_depth() -> None:
    # Property: a constant disparity gives Z = f B / d within 1e-5 m (f32 disparity); inf pixels drop.
    d = plane_disparity(0.75)
    d[0, 0] = np.inf
    c = uwcore.triangulate_disparity(d, ideal_calibration())
    pts, px = c.points, c.pixels
    assert pts.shape == (64 * 48 - 1, 3) and px.shape == (64 * 48 - 1, 2)
    assert np.max(np.abs(pts[:, 2] - 0.75)) < 1e-5
    x_expect = (px[:, 0] - 31.5) * pts[:, 2] / 60.0
    assert np.max(np.abs(pts[:, 0] - x_expect)) < 1e-5
    with pytest.raises(uwcore.InvalidParameterError):
        uwcore.triangulate_disparity(d, ideal_calibration(), frame="world")


def test_exact_refractive_triangulation_recovers_points() -> None:
    # Property: points projected with the exact housing model come back within 1e-9 m, gap < 1e-9 m.
    rig = uwcore.Rig.load(RIGS / "housing.json")
    rng = np.random.default_rng(5)
    pts = np.column_stack(
        [rng.uniform(-0.1, 0.2, 200), rng.uniform(-0.1, 0.1, 200), rng.uniform(0.4, 1.0, 200)]
    )
    proj = uwcore.project_refractive(rig, pts)
    left, right = proj.left_px, proj.right_px
    tri = uwcore.triangulate_refractive(rig, left, right)
    est, gap = tri.points, tri.gap_m
    assert np.max(np.linalg.norm(est - pts, axis=1)) < 1e-9
    assert np.max(gap) < 1e-9
    with pytest.raises(uwcore.MismatchError):
        uwcore.triangulate_refractive(rig, left, right[:5])


def noisy_plane_with_outliers() -> tuple[np.ndarray, int]:
    rng = np.random.default_rng(1)
    g = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 50), np.linspace(-0.5, 0.5, 50)), -1).reshape(
        -1, 2
    )
    inl = np.column_stack([g, 1.0 + 0.0003 * rng.standard_normal(len(g))])
    out = np.column_stack(
        [
            rng.uniform(-0.5, 0.5, (30, 2)),
            1.0 + rng.choice([-1, 1], 30) * rng.uniform(0.05, 0.3, 30),
        ]
    )
    return np.vstack([inl, out]), len(inl)


def test_outlier_removal_and_normals() -> None:
    # Properties: ROR (5 cm, > 4 neighbours) keeps exactly the 2500 inliers; SOR drops every
    # outlier; PCA normals are within 3 degrees of -z (facing the camera at the origin).
    pts, n_in = noisy_plane_with_outliers()
    kept = uwcore.radius_outlier_indices(pts, 0.05, 4)
    assert np.array_equal(kept, np.arange(n_in))
    sor = uwcore.statistical_outlier_indices(pts, k=8, std_ratio=1.0)
    assert sor.max() < n_in and len(sor) > 0.95 * n_in
    normals = uwcore.estimate_normals(pts[:n_in], k=12)
    assert np.min(normals @ np.array([0.0, 0.0, -1.0])) > np.cos(np.radians(3.0))
    with pytest.raises(uwcore.InvalidParameterError):
        uwcore.radius_outlier_indices(pts, -1.0)
    with pytest.raises(uwcore.InvalidParameterError):
        uwcore.estimate_normals(np.zeros((10, 2)))


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip(tmp_path: Path, binary: bool) -> None:
    # Property: write then read gives equal arrays (double positions exact, normals at f32).
    rng = np.random.default_rng(2)
    pts = rng.uniform(-1, 1, (300, 3))
    cols = rng.integers(0, 256, (300, 3), dtype=np.uint8)
    nrm = rng.standard_normal((300, 3))
    conf = rng.uniform(0, 1, 300).astype(np.float32)
    p = tmp_path / "c.ply"
    uwcore.write_ply(p, pts, colors=cols, normals=nrm, confidence=conf, binary=binary, double=True)
    back = uwcore.read_ply(p)
    assert np.array_equal(back.positions, pts)
    assert np.array_equal(back.colors, cols)
    assert np.array_equal(back.normals, nrm.astype(np.float32).astype(np.float64))
    assert np.array_equal(back.confidence, conf)
    assert back.triangles.shape == (0, 3)


def test_mesh_exports(tmp_path: Path) -> None:
    # Structure: the plane's 2.5-D mesh covers the grid; PLY mesh round-trips; GLB header, chunk
    # alignment and POSITION count / min / max are right; OBJ has one v/vt line per vertex and
    # its texture files exist.
    m = uwcore.mesh_from_disparity(plane_disparity(0.6), ideal_calibration())
    verts, tris, uvs = m.positions, m.triangles, m.uvs
    assert uvs is not None
    assert tris.shape == (2 * 63 * 47, 3) and uvs.shape == (len(verts), 2)
    uwcore.write_ply(tmp_path / "m.ply", verts, triangles=tris, double=True)
    back = uwcore.read_ply(tmp_path / "m.ply")
    assert np.array_equal(back.positions, verts) and np.array_equal(back.triangles, tris)

    glb = tmp_path / "m.glb"
    tex = np.zeros((48, 64, 3), dtype=np.uint8)
    uwcore.write_glb(glb, verts, triangles=tris, uvs=uvs, texture=tex)
    b = glb.read_bytes()
    magic, version, length = struct.unpack_from("<III", b, 0)
    assert (magic, version, length) == (0x46546C67, 2, len(b))
    jlen, jtype = struct.unpack_from("<II", b, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    doc = json.loads(b[20 : 20 + jlen])
    blen, btype = struct.unpack_from("<II", b, 20 + jlen)
    assert btype == 0x004E4942 and blen % 4 == 0 and 28 + jlen + blen == len(b)
    prim = doc["meshes"][0]["primitives"][0]
    pos = doc["accessors"][prim["attributes"]["POSITION"]]
    assert pos["count"] == len(verts)
    flipped = (verts * np.array([1.0, -1.0, -1.0])).astype(np.float32)
    assert np.allclose(pos["min"], flipped.min(0), atol=0) and np.allclose(
        pos["max"], flipped.max(0), atol=0
    )
    assert doc["accessors"][prim["indices"]]["count"] == tris.size

    paths = uwcore.write_obj(tmp_path / "m.obj", verts, tris, uvs=uvs, texture=tex)
    assert [Path(p).name for p in paths] == ["m.obj", "m.mtl", "m.png"]
    lines = (tmp_path / "m.obj").read_text().splitlines()
    assert sum(line.startswith("v ") for line in lines) == len(verts)
    assert sum(line.startswith("vt ") for line in lines) == len(verts)
    assert sum(line.startswith("f ") for line in lines) == len(tris)


def test_poisson_sphere() -> None:
    # Property: a sphere (r = 0.3 m, 2000 oriented samples) at 32 cells (22.5 mm) is recovered
    # with rms radial error < 0.15 cell and every vertex normal pointing outward.
    rng = np.random.default_rng(4)
    d = rng.standard_normal((2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    centre = np.array([0.1, 0.0, 1.0])
    m = uwcore.poisson_reconstruct(
        centre + 0.3 * d, d, resolution=32, trim_distance_cells=float("inf")
    )
    verts, tris, normals = m.positions, m.triangles, m.normals
    assert normals is not None
    assert len(tris) > 500 and tris.max() < len(verts)
    r = np.linalg.norm(verts - centre, axis=1)
    assert np.sqrt(np.mean((r - 0.3) ** 2)) < 0.15 * 0.6 * 1.2 / 32
    assert np.min(np.sum(normals * (verts - centre), axis=1)) > 0
