"""Per-pixel disparity bounds for census + SGM through the Python binding."""

import numpy as np
import pytest

import uwcore


def distractor_pair() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A target (left x 80..104, rows 16..48, disparity 34) whose texture appears twice in the
    right image: a noisy view at the true place (x 46..70, inside the right mask) and an exact copy
    at disparity 8 (x 72..96, outside it), as a second object with the same texture gives."""
    rng = np.random.default_rng(4)
    h, w = 64, 160
    bg = rng.integers(0, 256, size=(h, w + 64)).astype(np.float64)
    tgt = rng.integers(0, 256, size=(h, w + 64)).astype(np.float64)
    left = bg[:, :w].copy()
    left[16:48, 80:104] = tgt[16:48, 80:104]
    right = bg[:, 10 : w + 10].copy()
    right[16:48, 46:70] = np.clip(tgt[16:48, 80:104] + rng.uniform(-30, 30, size=(32, 24)), 0, 255)
    right[16:48, 72:96] = tgt[16:48, 80:104]
    left_mask = np.zeros((h, w), np.uint8)
    left_mask[16:48, 80:104] = 255
    right_mask = np.zeros((h, w), np.uint8)
    right_mask[16:48, 46:70] = 255
    return left.astype(np.uint8), right.astype(np.uint8), left_mask, right_mask


def test_mask_bounds_reject_a_repeated_texture_distractor() -> None:
    # Property: plain SGM picks the exact copy (disparity 8) on > 50 % of the target; with bounds
    # from both masks > 90 % of the target is within 1 px of 34, at > 70 % density.
    left, right, lm, rm = distractor_pair()
    on = lm > 0
    plain = uwcore.sgm(left, right, num_disparities=48, mask=lm, speckle_size=20).disparity
    assert np.mean(np.abs(plain[on] - 8) <= 1) > 0.5
    b = uwcore.disparity_bounds_from_masks(lm, rm, lo=0.0, hi=47.0, margin_px=2.0)
    lo, hi = b.lo, b.hi
    assert lo.shape == left.shape and lo.dtype == np.float32
    assert np.all(lo[~on] > hi[~on])  # no search outside the left mask
    r = uwcore.sgm(
        left, right, num_disparities=48, mask=lm, speckle_size=20, bounds_lo=lo, bounds_hi=hi
    )
    disp, conf = r.disparity, r.confidence
    d = disp[on]
    assert np.mean(np.isfinite(d)) > 0.7
    assert np.mean(np.abs(d[np.isfinite(d)] - 34) <= 1) > 0.9
    assert np.all(conf[np.isinf(disp)] == 0)


def test_bounds_need_both_arrays_at_the_image_size() -> None:
    left, right, lm, _ = distractor_pair()
    lo = np.zeros(left.shape, np.float32)
    with pytest.raises(ValueError, match="both"):
        uwcore.sgm(left, right, num_disparities=48, bounds_lo=lo)
    with pytest.raises(uwcore.MismatchError):
        uwcore.sgm(
            left, right, num_disparities=48, bounds_lo=lo[:, :100], bounds_hi=lo[:, :100] + 40
        )
    # lo > hi everywhere: nothing is searched, nothing is returned.
    disp = uwcore.sgm(left, right, num_disparities=48, bounds_lo=lo + 5, bounds_hi=lo + 4).disparity
    assert np.all(np.isinf(disp))
