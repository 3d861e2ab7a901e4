"""Calibration from numpy images (uwcore.calibrate_stereo_images) on rendered under-water views."""

import numpy as np
import pytest

import uwcore


def test_calibrates_rendered_pairs_and_reports_partial_views() -> None:
    # Property: from 8 rendered under-water pairs (view 4 is a partial board by design) the stereo
    # fit has RMS < 0.5 px, a baseline within 1 % of the true 100 mm, and view 4 is reported as
    # rejected with the detector's reason instead of failing the calibration.
    lefts, rights = [], []
    for i in range(8):
        lefts.append(uwcore.render_calib_view("housing", i, "left", scale=0.35)[0])
        rights.append(uwcore.render_calib_view("housing", i, "right", scale=0.35)[0])
    res = uwcore.calibrate_stereo_images(lefts, rights, 9, 6, 25.0)
    assert res["rms_px"] < 0.5
    assert abs(res["baseline_m"] - 0.1) < 0.001
    assert any(r["view"] == 4 for r in res["rejected"])
    assert all("corners" in r["reason"] or "checkerboard" in r["reason"] for r in res["rejected"])


def test_mismatched_inputs_raise() -> None:
    img = np.zeros((64, 80), np.uint8)
    with pytest.raises(uwcore.MismatchError):
        uwcore.calibrate_stereo_images([img], [], 9, 6, 25.0)
    with pytest.raises(uwcore.MismatchError):
        uwcore.calibrate_stereo_images([img, img], [img, np.zeros((60, 80), np.uint8)], 9, 6, 25.0)
