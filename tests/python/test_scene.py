"""Tests of the scene simulator bindings (uwcore.render_scene)."""

import json

import numpy as np
import pytest

import uwcore


def test_render_scene_shapes_and_determinism():
    # Property: arrays have the requested size and dtypes; the same seed gives identical arrays.
    a = uwcore.render_scene("board", pattern="dots", seed=3, size=(96, 80), supersample=1)
    b = uwcore.render_scene("board", pattern="dots", seed=3, size=(96, 80), supersample=1)
    assert a.left.shape == (80, 96, 3) and a.left.dtype == np.uint8
    assert a.disparity.shape == (80, 96) and a.disparity.dtype == np.float32
    assert a.left_mask.dtype == np.bool_ and a.right_mask.shape == (80, 96)
    for k in ("left", "right", "disparity", "vertical_offset", "depth", "left_mask", "right_mask"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert json.loads(a.scene_json)["seed"] == 3


def test_mask_matches_finite_depth_and_disparity_is_positive():
    # Property: depth is finite exactly on the mask, between 0.4 and 0.8 m for a board at 0.6 m;
    # valid disparities are positive (zero-disparity rectification, finite depth).
    r = uwcore.render_scene("board", pattern="none", seed=1, size=(96, 80), supersample=1)
    assert np.array_equal(np.isfinite(r.depth), r.left_mask)
    d = r.depth[r.left_mask]
    assert d.min() > 0.4 and d.max() < 0.8
    assert r.disparity is not None
    disp = r.disparity[np.isfinite(r.disparity)]
    assert disp.size > 100 and disp.min() > 0


def test_pattern_off_equals_clean():
    # Property: without pattern and bubbles the image is the clean texture, byte for byte.
    r = uwcore.render_scene("head", pattern="none", size=(64, 48), supersample=1)
    assert np.array_equal(r.left, r.clean_left)


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(uwcore.InvalidParameterError, match="mesh:PATH"):
        uwcore.render_scene("cube", size=(64, 48))
    with pytest.raises(uwcore.InvalidParameterError, match="much-near"):
        uwcore.render_scene("board", bubbles="lots", size=(64, 48))


def test_render_and_folder_records_share_names(tmp_path):
    # Property: the folder written by render_scene(out=...) reads back (load_scene_dir) with the
    # same attribute names and the same arrays for left, right, left_mask, right_mask and
    # disparity (PNG and PFM are lossless), the mesh within float32 rounding (PLY), and the same
    # target depth; records are frozen and to_dict() nests the mesh as a dict.
    a = uwcore.render_scene(
        "board", pattern="dots", seed=2, size=(96, 80), supersample=1, out=tmp_path
    )
    b = uwcore.load_scene_dir(tmp_path)
    for k in ("left", "right", "left_mask", "right_mask", "disparity"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert b.mesh is not None and b.mesh.triangles.shape == a.mesh.triangles.shape
    assert np.abs(b.mesh.positions - a.mesh.positions).max() < 1e-6
    assert a.depth_m == b.depth_m == 0.6
    with pytest.raises(AttributeError):
        a.left = a.right  # type: ignore[misc]
    d = a.to_dict()
    assert isinstance(d["mesh"], dict) and d["mesh"]["positions"] is not None
    assert "SceneRender(" in repr(a) and "array(uint8, [80, 96, 3])" in repr(a)
