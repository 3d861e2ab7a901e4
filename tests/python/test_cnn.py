"""The learned (CNN) matchers through the Python binding: features, cost volumes, matching.

These hold for any weights (the shipped ones, trained or random stand-ins): shapes, the cost
convention against numpy, the mask, errors. A build without `models/` skips them.
"""

from pathlib import Path

import numpy as np
import pytest

import uwcore


def shifted_pair(d: int, h: int = 48, w: int = 96) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    tex = (
        rng.integers(0, 256, size=(h // 2, (w + 40) // 2), dtype=np.uint8).repeat(2, 0).repeat(2, 1)
    )
    left = tex[:, 20 : 20 + w]
    right = tex[:, 20 + d : 20 + d + w]  # right pixel x sees left pixel x + d
    return np.ascontiguousarray(left), np.ascontiguousarray(right)


MODELS = Path(__file__).resolve().parents[2] / "models"


def shipped(fn, *args, **kwargs):  # type: ignore[no-untyped-def]
    """Calls fn, skipping the test when the source tree (which the build embeds) has no shipped
    weights: decided by the files, not by the error's text."""
    if not all((MODELS / m / "features.onnx").is_file() for m in ("mc-cnn-fast", "ms-cnn-fcn")):
        pytest.skip(f"no shipped weights in {MODELS}")
    return fn(*args, **kwargs)


def test_features_shape_and_dot_cost_convention() -> None:
    # Property: cnn_features gives (C, H, W) float32 with unit-length mc-cnn-fast vectors
    # (within 1e-4), and cost_volume without a head is minus their dot product at (x, x - d)
    # (within 1e-5), inf where x - d leaves the image.
    left, right = shifted_pair(6)
    fl = shipped(uwcore.cnn_features, left, matcher="mc-cnn-fast", backend="cpu")
    fr = shipped(uwcore.cnn_features, right, matcher="mc-cnn-fast", backend="cpu")
    assert fl.dtype == np.float32 and fl.ndim == 3 and fl.shape[1:] == left.shape
    assert np.allclose(np.linalg.norm(fl, axis=0), 1.0, atol=1e-4)
    v = uwcore.cost_volume(fl, fr, min_disparity=2, num_disparities=10)
    assert v.shape == (*left.shape, 10) and v.dtype == np.float32
    y, x, k = 20, 50, 4
    assert abs(v[y, x, k] + float(fl[:, y, x] @ fr[:, y, x - 2 - k])) < 1e-5
    assert np.all(np.isinf(v[:, 0, :])) and np.all(np.isinf(v[:, 5, 4:]))
    assert np.all(np.isfinite(v[:, 11:, :]))


def test_fcn_head_by_matcher_name() -> None:
    # Property: the fcn matcher's head scores every in-image pair (finite), differently from
    # the dot product of the same features.
    left, right = shifted_pair(4)
    fl = shipped(uwcore.cnn_features, left, matcher="ms-cnn-fcn", backend="cpu")
    fr = shipped(uwcore.cnn_features, right, matcher="ms-cnn-fcn", backend="cpu")
    vh = shipped(uwcore.cost_volume, fl, fr, 0, 8, head="ms-cnn-fcn")
    vd = uwcore.cost_volume(fl, fr, 0, 8)
    assert np.all(np.isfinite(vh[:, 8:, :])) and not np.allclose(vh[:, 8:], vd[:, 8:])


@pytest.mark.parametrize("aggregate", ["sgm", "none"])
def test_match_cnn_respects_the_mask_and_finds_a_shift(aggregate: str) -> None:
    # Property: pixels outside the mask get inf and confidence 0; inside, mc-cnn-fast finds a
    # constant shift of 7 px within 1 px on more than half of the pixels (a loose bound that
    # any usable descriptor meets: random weights reach > 90 %).
    left, right = shifted_pair(7)
    mask = np.zeros_like(left)
    mask[8:40, 30:80] = 255
    d, c = shipped(
        uwcore.match_cnn,
        left,
        right,
        matcher="mc-cnn-fast",
        min_disparity=0,
        num_disparities=16,
        backend="cpu",
        aggregate=aggregate,
        mask=mask,
    )
    assert d.shape == left.shape and d.dtype == np.float32 and c.dtype == np.float32
    assert np.all(np.isinf(d[mask == 0])) and np.all(c[mask == 0] == 0)
    inside = d[mask != 0]
    assert np.mean(np.abs(inside - 7) <= 1.0) > 0.5
    assert np.all((c >= 0) & (c <= 1))


def test_bad_inputs_name_the_input() -> None:
    left, right = shifted_pair(3)
    with pytest.raises(uwcore.InvalidParameterError, match="auto, wgpu, ort or cpu"):
        uwcore.match_cnn(left, right, matcher="mc-cnn-fast", backend="cuda")
    with pytest.raises(uwcore.InvalidParameterError, match="no-such.onnx"):
        uwcore.cnn_features(left, matcher="mc-cnn-fast", model="/nonexistent/no-such.onnx")
    with pytest.raises(uwcore.InvalidParameterError, match="none|sgm"):
        uwcore.match_cnn(
            left, right, matcher="mc-cnn-fast", model="/nonexistent/x.onnx", aggregate="max"
        )
    with pytest.raises(uwcore.InvalidParameterError, match="learned"):
        uwcore.reconstruct(
            "housing",
            np.zeros((8, 8, 3), np.uint8),
            np.zeros((8, 8, 3), np.uint8),
            matcher="sgm",
            backend="cpu",
        )
