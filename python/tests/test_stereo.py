"""Census + SGM through the Python binding."""

import numpy as np
import pytest

import uwcore


def shifted_pair(d: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(2)
    tex = rng.choice([40, 210], size=(64, 200)).astype(np.uint8)
    left = tex[:, 40:168]
    right = tex[:, 40 + d : 168 + d]  # right pixel x sees left pixel x + d
    return np.ascontiguousarray(left), np.ascontiguousarray(right)


def test_sgm_recovers_a_constant_shift() -> None:
    # Property: a pure shift of a random-dot image gives that disparity within 1 px on > 95 % of
    # the pixels whose right correspondence exists, with a median error below 0.1 px (the
    # parabola fit on census costs has some pixel-locking bias, so a tighter bound per pixel
    # would not hold).
    left, right = shifted_pair(13)
    disp, conf = uwcore.sgm(left, right, num_disparities=32)
    assert disp.shape == left.shape and disp.dtype == np.float32
    region = disp[:, 32:]
    good = np.isfinite(region) & (np.abs(region - 13) < 1.0)
    assert good.mean() > 0.95
    assert np.median(np.abs(region[np.isfinite(region)] - 13)) < 0.1
    assert np.all(conf[np.isinf(disp)] == 0)


def test_sgm_refuses_mismatched_sizes() -> None:
    left, right = shifted_pair(5)
    with pytest.raises(uwcore.MismatchError):
        uwcore.sgm(left, right[:, :100], num_disparities=16)
