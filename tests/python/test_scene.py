"""Tests of the scene simulator bindings (uwcore.render_scene)."""

import json

import numpy as np
import pytest

import uwcore


def test_render_scene_shapes_and_determinism():
    # Property: arrays have the requested size and dtypes; the same seed gives identical arrays.
    a = uwcore.render_scene("board", pattern="dots", seed=3, size=(96, 80), supersample=1)
    b = uwcore.render_scene("board", pattern="dots", seed=3, size=(96, 80), supersample=1)
    assert a["left"].shape == (80, 96, 3) and a["left"].dtype == np.uint8
    assert a["disparity"].shape == (80, 96) and a["disparity"].dtype == np.float32
    assert a["mask"].dtype == np.bool_
    for k in ("left", "right", "disparity", "vertical_offset", "depth", "mask"):
        assert np.array_equal(a[k], b[k]), k
    assert json.loads(a["scene_json"])["seed"] == 3


def test_mask_matches_finite_depth_and_disparity_is_positive():
    # Property: depth is finite exactly on the mask, between 0.4 and 0.8 m for a board at 0.6 m;
    # valid disparities are positive (zero-disparity rectification, finite depth).
    r = uwcore.render_scene("board", pattern="none", seed=1, size=(96, 80), supersample=1)
    assert np.array_equal(np.isfinite(r["depth"]), r["mask"])
    d = r["depth"][r["mask"]]
    assert d.min() > 0.4 and d.max() < 0.8
    disp = r["disparity"][np.isfinite(r["disparity"])]
    assert disp.size > 100 and disp.min() > 0


def test_pattern_off_equals_clean():
    # Property: without pattern and bubbles the image is the clean texture, byte for byte.
    r = uwcore.render_scene("head", pattern="none", size=(64, 48), supersample=1)
    assert np.array_equal(r["left"], r["clean_left"])


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(uwcore.InvalidParameterError, match="mesh:PATH"):
        uwcore.render_scene("cube", size=(64, 48))
    with pytest.raises(uwcore.InvalidParameterError, match="much-near"):
        uwcore.render_scene("board", bubbles="lots", size=(64, 48))
