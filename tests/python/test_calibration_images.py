"""Calibration from images (uwcore.calibrate_stereo_images / calibrate_stereo_folder, the Rust
code behind `uw-recon calibrate`) on rendered under-water views."""

from pathlib import Path

import numpy as np
import pytest

import uwcore
from pngs import write_png


def rendered_pairs() -> tuple[list[np.ndarray], list[np.ndarray]]:
    lefts = [uwcore.render_calib_view("housing", i, "left", scale=0.35).image for i in range(8)]
    rights = [uwcore.render_calib_view("housing", i, "right", scale=0.35).image for i in range(8)]
    return lefts, rights


def test_calibrates_rendered_pairs_and_reports_partial_views() -> None:
    # Property: from 8 rendered under-water pairs (view 4 is a partial board by design) the stereo
    # fit has RMS < 0.5 px, a baseline within 1 % of the true 100 mm, and view 4 is reported as
    # rejected with the detector's reason instead of failing the calibration.
    lefts, rights = rendered_pairs()
    res = uwcore.calibrate_stereo_images(lefts, rights, 9, 6, 0.025)
    assert res.stereo.rms_px < 0.5
    assert abs(res.stereo.baseline_m - 0.1) < 0.001
    assert res.view_ids == [str(i) for i in range(8)]
    assert any(r.view == 4 and r.id == "4" for r in res.rejected)
    assert all("corners" in r.reason or "checkerboard" in r.reason for r in res.rejected)
    assert 4 not in res.stereo.views
    d = res.to_dict()
    assert d["stereo"]["rms_px"] == res.stereo.rms_px and d["rejected"][0]["camera"] in (
        "left",
        "right",
    )


def test_folder_gives_the_images_result_and_rejects_a_missing_file(tmp_path: Path) -> None:
    # Property: the same pairs written as left_<id>.png / right_<id>.png give the same fit as the
    # images (same bytes in, same code), and a missing right file is a rejected view named
    # after the file, not an error.
    lefts, rights = rendered_pairs()
    mem = uwcore.calibrate_stereo_images(lefts, rights, 9, 6, 0.025)
    for i, (left, r) in enumerate(zip(lefts, rights)):
        write_png(tmp_path / f"left_{i:03}.png", left)
        write_png(tmp_path / f"right_{i:03}.png", r)
    disk = uwcore.calibrate_stereo_folder(tmp_path, 9, 6, 0.025)
    assert (
        disk.stereo.rms_px == mem.stereo.rms_px and disk.stereo.baseline_m == mem.stereo.baseline_m
    )
    assert disk.view_ids == [f"{i:03}" for i in range(8)]
    (tmp_path / "right_002.png").unlink()
    res = uwcore.calibrate_stereo_folder(tmp_path, 9, 6, 0.025)
    missing = [r for r in res.rejected if r.id == "002"]
    assert [(r.camera, r.reason) for r in missing] == [("right", "no right_002.png")]
    assert 2 not in res.stereo.views


def test_bad_inputs_raise() -> None:
    # Property: unpaired lists, a size mismatch within a camera, too few boards and a folder
    # without images raise uw errors that say what is wrong.
    img = np.zeros((64, 80), np.uint8)
    with pytest.raises(uwcore.MismatchError, match="1 left images but 0 right"):
        uwcore.calibrate_stereo_images([img], [], 9, 6, 0.025)
    with pytest.raises(uwcore.MismatchError, match="right image 1: image is 80x60"):
        uwcore.calibrate_stereo_images([img, img], [img, np.zeros((60, 80), np.uint8)], 9, 6, 0.025)
    with pytest.raises(uwcore.InvalidParameterError, match="only 0 left image"):
        uwcore.calibrate_stereo_images([img] * 3, [img] * 3, 9, 6, 0.025)
    with pytest.raises(uwcore.InvalidParameterError, match="square_m"):
        uwcore.calibrate_stereo_images([img] * 3, [img] * 3, 9, 6, -1.0)
    with pytest.raises(OSError):
        uwcore.calibrate_stereo_folder("/nonexistent-uw-calib", 9, 6, 0.025)


def test_board_points_are_row_major_metres() -> None:
    # Property: corner (c, r) of a 9x6 board with 25 mm squares is at (0.025 c, 0.025 r, 0).
    p = uwcore.board_points(9, 6, 0.025)
    assert p.shape == (54, 3)
    assert np.allclose(p[10], [0.025, 0.025, 0.0]) and np.allclose(p[53], [0.2, 0.125, 0.0])
