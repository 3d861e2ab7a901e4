"""Calibration from images (uwcore.calibrate_stereo_images / calibrate_stereo_folder, the Rust
code behind `uw-recon calibrate`) on rendered under-water views."""

import json
from pathlib import Path
from typing import Any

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


def scaled_camera(cam: dict[str, Any], s: float) -> dict[str, Any]:
    """`PinholeCamera::scaled`: the same camera for images `s` times the size."""
    out = dict(cam)
    out.update(
        width=round(cam["width"] * s),
        height=round(cam["height"] * s),
        fx=cam["fx"] * s,
        fy=cam["fy"] * s,
        cx=(cam["cx"] + 0.5) * s - 0.5,
        cy=(cam["cy"] + 0.5) * s - 0.5,
    )
    return out


def test_the_port_fit_gives_the_rig_its_physical_section(tmp_path: Path) -> None:
    # Property: with the true cameras as the rig's in-air calibration, the port fit on 8
    # rendered under-water pairs (448x358) returns a rig with the given glass and indices, both
    # lens-to-glass distances within 3 of their reported standard deviations of the true 5 mm,
    # an RMS below the start distance's and the under-water calibration in the in-air one's
    # place; the input rig is unchanged. A rig without an in-air calibration and a NaN index raise errors naming the
    # fix.
    true_rig = json.loads(uwcore.builtin_rig("housing").to_json())
    phys = true_rig["physical"]
    port = phys["left"]["port"]
    water = tmp_path / "water"
    water.mkdir()
    for side in ("left", "right"):
        for i in range(8):
            v = uwcore.render_calib_view("housing", i, side, scale=0.35, seed=10400)
            write_png(water / f"{side}_{i:03}.png", v.image)
    head = {"format": true_rig["format"], "version": true_rig["version"]}
    air = {
        "depth_m": None,
        "left": scaled_camera(phys["left"]["camera"], 0.35),
        "right": scaled_camera(phys["right"]["camera"], 0.35),
        "left_from_right": phys["left_from_right"],
    }
    rig = uwcore.Rig.from_json(json.dumps({**head, "name": "air", "calibrations": [air]}))
    known = {"glass_thickness_m": port["glass_thickness_m"], "n_glass": port["n_glass"]}
    fit = uwcore.fit_ports_folder(water, rig, 9, 6, 0.025, n_water=port["n_water"], **known)
    for d, std in zip(fit.lens_to_glass_m, fit.lens_to_glass_std_m):
        assert std is not None and abs(d - 0.005) < 3 * std, fit
    assert fit.rms_px < fit.start_rms_px and fit.converged
    out = json.loads(fit.rig.to_json())
    assert len(out["calibrations"]) == 1 and out["calibrations"][0]["depth_m"] > 0.3
    for side in ("left", "right"):
        p = out["physical"][side]["port"]
        assert (p["glass_thickness_m"], p["n_glass"]) == (0.01, port["n_glass"])
    assert "physical" not in json.loads(rig.to_json())
    tagged = {**air, "depth_m": 0.6}
    wet = uwcore.Rig.from_json(json.dumps({**head, "name": "wet", "calibrations": [tagged]}))
    with pytest.raises(uwcore.InvalidParameterError, match="--in-air"):
        uwcore.fit_ports_folder(water, wet, 9, 6, 0.025, n_water=1.34, **known)
    with pytest.raises(uwcore.InvalidParameterError, match="n_water"):
        uwcore.fit_ports_folder(water, rig, 9, 6, 0.025, n_water=float("nan"), **known)
