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
    r = uwcore.sgm(left, right, num_disparities=32)
    disp, conf = r.disparity, r.confidence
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


def slanted_pair(
    w: int = 200, h: int = 96, d0: float = 8.0, slope: float = 0.05
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random-dot plane whose disparity grows from d0 by `slope` px per column, exact sub-pixel."""
    rng = np.random.default_rng(3)
    tw = 2 * w + 64
    tex = rng.choice([40.0, 210.0], size=(h, tw))
    k = np.array([1.0, 2.0, 1.0]) / 4
    tex = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 1, tex)
    tex = np.apply_along_axis(lambda c: np.convolve(c, k, mode="same"), 0, tex)
    cols = np.arange(tw)
    sample = lambda xs: np.stack([np.interp(xs, cols, tex[y]) for y in range(h)])  # noqa: E731
    xs = np.arange(w, dtype=np.float64)
    left = sample(xs)
    right = sample((xs + d0) / (1 - slope))  # right pixel xr sees xl with xl - d(xl) = xr
    truth = np.broadcast_to(d0 + slope * xs, (h, w)).astype(np.float32)
    return np.round(left).astype(np.uint8), np.round(right).astype(np.uint8), truth


def test_semi_dense_recovers_a_slanted_plane() -> None:
    # Property: on an exact random-dot slanted plane (disparity 8..18), > 97 % of the pixels
    # whose every searched disparity has a right pixel are within 1 px, the median error is
    # below 0.2 px, and invalid pixels have confidence 0.
    left, right, truth = slanted_pair()
    r = uwcore.semi_dense(left, right, num_disparities=32)
    disp, conf = r.disparity, r.confidence
    assert disp.shape == left.shape and disp.dtype == np.float32 and conf.dtype == np.float32
    region, t = disp[:, 32:], truth[:, 32:]
    assert (np.isfinite(region) & (np.abs(region - t) < 1.0)).mean() > 0.97
    assert np.median(np.abs(region - t)[np.isfinite(region)]) < 0.2
    assert np.all(conf[np.isinf(disp)] == 0) and np.all((conf >= 0) & (conf <= 1))


def test_semi_dense_mask_and_errors() -> None:
    # Property: nothing outside the mask gets a disparity; bad input raises the module's errors.
    left, right, _ = slanted_pair()
    mask = np.zeros(left.shape, np.uint8)
    mask[20:70, 60:150] = 255
    disp = uwcore.semi_dense(left, right, num_disparities=32, mask=mask).disparity
    assert np.all(np.isinf(disp[mask == 0]))
    assert np.isfinite(disp[mask != 0]).mean() > 0.9
    with pytest.raises(uwcore.MismatchError):
        uwcore.semi_dense(left, right[:, :100], num_disparities=16)
    with pytest.raises(uwcore.InvalidParameterError, match="support_step"):
        uwcore.semi_dense(left, right, num_disparities=32, support_step=0)
