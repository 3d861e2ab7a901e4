"""Disparity metrics and PFM round trips through uwcore."""

import numpy as np
import pytest

import uwcore


def test_disparity_metrics_count_errors_by_threshold_and_density():
    # Property: of 4 finite truth pixels, one estimate is missing (density 75 %), one is off by
    # 0.75 px, one by 3 px, one exact: bad-0.5 = 2/3, bad-2 = 1/3, bad-4 = 0, EPE = 3.75/3
    # (exact to 1e-9), and the masked-out fifth pixel is ignored.
    truth = np.array([[10, 10, 10, 10, 10]], np.float32)
    est = np.array([[np.inf, 10.75, 13, 10, 0]], np.float32)
    mask = np.array([[255, 255, 255, 255, 0]], np.uint8)
    m = uwcore.disparity_metrics(est, truth, mask)
    assert m.density_percent == pytest.approx(75.0)
    assert m.bad_0_5_percent == pytest.approx(200 / 3)
    assert m.bad_2_percent == pytest.approx(100 / 3)
    assert m.bad_4_percent == 0.0
    assert m.epe_px == pytest.approx(3.75 / 3, abs=1e-9)
    assert m.gt_pixels == 4 and m.evaluated_pixels == 3


def test_disparity_metrics_reject_mismatched_sizes():
    with pytest.raises(uwcore.MismatchError):
        uwcore.disparity_metrics(np.zeros((4, 5), np.float32), np.zeros((5, 4), np.float32))


def test_pfm_round_trip_is_bit_exact_and_keeps_inf(tmp_path):
    # Property: write then read returns the same float32 values bit for bit, inf included, with
    # the top row first.
    rng = np.random.default_rng(3)
    a = rng.normal(size=(7, 9)).astype(np.float32)
    a[0, 0] = np.inf
    p = tmp_path / "d.pfm"
    uwcore.write_pfm(p, a)
    b = uwcore.read_pfm(p)
    assert b.dtype == np.float32 and b.shape == (7, 9)
    assert np.array_equal(a.view(np.uint32), b.view(np.uint32))


def test_read_pfm_names_a_broken_file(tmp_path):
    p = tmp_path / "bad.pfm"
    p.write_bytes(b"P5\n1 1\n255\n\0")
    with pytest.raises(uwcore.UwError, match="bad.pfm"):
        uwcore.read_pfm(p)
