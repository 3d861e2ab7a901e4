"""Tests of the reconstruction pipeline bindings (uwcore.reconstruct, load_scene_dir, score)."""

import json

import numpy as np
import pytest

import uwcore


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A 320x240 fish at 0.6 m with the wave pattern, written to a folder."""
    out = tmp_path_factory.mktemp("scene")
    uwcore.render_scene(
        "fish", depth_m=0.6, pattern="wave", seed=4, size=(320, 240), supersample=1, out=out
    )
    return uwcore.load_scene_dir(out)


def test_reconstruct_returns_consistent_arrays_and_scores(scene):
    # Property: shapes and dtypes as documented; every point lies in front of the camera within
    # the depth range; SGM on this scene scores EPE < 1 px, density > 60 % and shape RMSE < 6 mm
    # (1 px of disparity is ~10 mm here).
    r = uwcore.reconstruct(
        scene.rig,
        scene.left,
        scene.right,
        scene.left_mask,
        scene.right_mask,
        depth_range_m=(0.4, 0.9),
    )
    h, w = scene.left.shape[:2]
    assert r.disparity.shape == (h, w) and r.disparity.dtype == np.float32
    n = r.points.shape[0]
    assert r.colors is not None and r.normals is not None
    assert (
        n > 1000
        and r.points.shape == (n, 3)
        and r.colors.shape == (n, 3)
        and r.normals.shape == (n, 3)
    )
    assert r.pixels.shape == (n, 2) and r.pixels.dtype == np.uint32
    z = r.points[:, 2]
    assert z.min() >= 0.4 and z.max() <= 0.9
    assert r.mesh is not None
    assert r.mesh.triangles.shape[1] == 3 and r.mesh.triangles.max() < r.mesh.positions.shape[0]
    assert set(r.timings) >= {"rectify", "match", "triangulate", "normals", "mesh"}
    s = uwcore.score(r, scene.disparity, scene.mesh)
    assert s.epe_px is not None and s.density_percent is not None and s.rmse_mm is not None
    assert s.epe_px < 1.0 and s.density_percent > 60.0 and s.rmse_mm < 6.0, s
    assert s.points == n
    assert json.loads(r.summary_json)["points"] == n
    # The Python record is the one metrics record: the same fields in the same order.
    assert list(s.to_dict()) == uwcore.SCORE_FIELDS


def test_truth_disparity_scores_zero(scene):
    # Property: scoring the ground truth against itself gives 0 % bad pixels and 0 px EPE.
    r = uwcore.reconstruct(
        scene.rig, scene.left, scene.right, scene.left_mask, depth_range_m=(0.4, 0.9), mesh=False
    )
    assert scene.disparity is not None
    r.disparity[...] = scene.disparity  # records are frozen; their arrays are writable
    s = uwcore.score(r, scene.disparity)
    assert s.bad_0_5_percent == 0.0 and s.epe_px == 0.0 and s.rmse_mm is None


def test_exact_and_semi_dense_and_outputs(scene, tmp_path):
    # Property: exact triangulation keeps the approximate points of the same matches (same count,
    # within 5 mm of each other at the calibration depth); the semi-dense matcher runs; `out`
    # writes the mesh files.
    r = uwcore.reconstruct(
        scene.rig,
        scene.left,
        scene.right,
        scene.left_mask,
        matcher="semi-dense",
        exact=True,
        out=tmp_path,
    )
    a = r.approximate_points
    assert a is not None and a.shape == r.points.shape
    assert np.median(np.linalg.norm(a - r.points, axis=1)) < 5e-3
    for name in ("cloud.ply", "mesh.glb", "mesh.obj", "disparity.pfm", "summary.json"):
        assert (tmp_path / name).is_file(), name


def test_the_sweep_matches_through_the_rig_and_needs_its_physical_section(scene):
    # Property: matcher="sweep" (the exact-refraction plane sweep) reconstructs the fish with
    # shape RMSE < 6 mm and density > 60 % (1 px of disparity is ~10 mm here), its summary names
    # it, and a rig without the physical section is refused naming it and the fix.
    r = uwcore.reconstruct(
        scene.rig,
        scene.left,
        scene.right,
        scene.left_mask,
        matcher="sweep",
        depth_range_m=(0.4, 0.9),
        mesh=False,
    )
    s = uwcore.score(r, scene.disparity, scene.mesh)
    assert s.density_percent is not None and s.rmse_mm is not None
    assert s.density_percent > 60.0 and s.rmse_mm < 6.0, s
    assert json.loads(r.summary_json)["matcher"] == "sweep"
    flat = json.loads(scene.rig.to_json())
    flat.pop("physical")
    rig = uwcore.Rig.from_json(json.dumps(flat))
    with pytest.raises(uwcore.InvalidParameterError, match="physical.*fit-port"):
        uwcore.reconstruct(rig, scene.left, scene.right, scene.left_mask, matcher="sweep")


def test_bad_input_raises_clear_errors(scene):
    # Property: size mismatch and an unknown matcher raise uw errors that say what is wrong.
    with pytest.raises(uwcore.MismatchError, match="right image is 100x80"):
        uwcore.reconstruct(scene.rig, scene.left, np.zeros((80, 100, 3), np.uint8))
    with pytest.raises(
        uwcore.InvalidParameterError, match=r"unknown matcher \"bm\"; use one of sgm, .*semi-dense"
    ):
        uwcore.reconstruct(scene.rig, scene.left, scene.right, matcher="bm")
    with pytest.raises(uwcore.InvalidParameterError, match="disparity range larger than the image"):
        uwcore.reconstruct(scene.rig, scene.left, scene.right, depth_range_m=(0.02, 1.0))
    with pytest.raises(uwcore.FormatError, match="not a folder"):
        uwcore.load_scene_dir("/nonexistent-uw-scene")


def test_the_approximation_check_warns_where_the_points_carry_its_error(scene, tmp_path):
    # Property: on the `tank` rig (cameras 50 mm behind the glass) the central approximation is
    # off by more than the 0.5 %-of-depth bound somewhere in the depth range: reconstructing
    # with it (exact=False) raises one UserWarning naming --exact, and the summary carries the
    # check ("exceeds"); the default triangulates exactly through the rig's physical section and
    # does not warn. The housing rig (5 mm) stays within the bound and silent either way.
    import warnings

    uwcore.render_scene(
        "fish", depth_m=0.6, rig="tank", seed=5, size=(160, 120), supersample=1, out=tmp_path
    )
    tank = uwcore.load_scene_dir(tmp_path)
    for sc, exact, warns in [(tank, False, True), (tank, None, False), (scene, False, False)]:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            r = uwcore.reconstruct(sc.rig, sc.left, sc.right, sc.left_mask, exact=exact, mesh=False)
        ours = [w for w in caught if "central approximation" in str(w.message)]
        assert len(ours) == int(warns), [str(w.message) for w in caught]
        assert all(
            issubclass(w.category, UserWarning) and "--exact" in str(w.message) for w in ours
        )
        check = json.loads(r.summary_json)["approximation"]["check"]["status"]
        assert check == ("within" if sc is scene else "exceeds"), check
