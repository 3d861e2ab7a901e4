"""One pipeline configuration for every caller: `uwcore.pipeline_config` / `uwcore.reconstruct`
keyword settings, `uw-recon reconstruct --print-config` and `python -m uwcore.batch` flags describe
the same `uw_pipeline::Config`; masks given are used."""

import argparse
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import uwcore
from uwcore import batch

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("UW_RECON", ROOT / "target" / "debug" / "uw-recon"))


def cli_config(*flags: str) -> dict:
    if not BIN.exists():
        pytest.fail(
            f"{BIN} is missing: run `cargo build -p uw-recon` (or `cargo test`) first, or set UW_RECON"
        )
    r = subprocess.run(
        [
            str(BIN),
            "reconstruct",
            "--scene-dir",
            "unused",
            "--out",
            "unused",
            "--print-config",
            "--json",
            *flags,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_the_same_intent_gives_the_same_config_through_every_caller():
    # Property: one intent (a preset, a matcher, a mask source, a texture, erased matching, a
    # depth range, exact triangulation) through the command line, Python's keyword settings and
    # uwcore.batch's flags gives the same resolved configuration, key for key.
    cli = cli_config(
        "--preset",
        "fast",
        "--matcher",
        "semi-dense",
        "--mask",
        "none",
        "--texture",
        "raw",
        "--match-on",
        "erased",
        "--depth-range-m",
        "0.4:0.9",
        "--exact",
    )
    py = uwcore.pipeline_config(
        preset="fast",
        matcher="semi-dense",
        mask="none",
        texture="raw",
        match_on="erased",
        depth_range_m=(0.4, 0.9),
        exact=True,
    )
    ns = argparse.Namespace(
        preset="fast",
        config=None,
        matcher="semi-dense",
        mask="none",
        texture="raw",
        match_on="erased",
        depth_range_m="0.4:0.9",
        set=["triangulation=exact"],
    )
    via_batch = batch.pipeline_config_of(ns)
    assert cli == py == via_batch
    assert py["matcher"]["name"] == "semi-dense" and py["masks"]["source"] == "none"
    assert py["erase"]["enabled"] is True and py["triangulation"] == "exact"
    assert py["depth"]["range_m"] == [0.4, 0.9]


def test_a_config_file_is_read_the_same_by_python_and_the_cli(tmp_path):
    # Property: a TOML file written by --print-config (every key) and read back by both callers
    # gives the configuration that was printed.
    if not BIN.exists():
        pytest.fail(f"{BIN} is missing")
    text = subprocess.run(
        [
            str(BIN),
            "reconstruct",
            "--scene-dir",
            "u",
            "--out",
            "u",
            "--print-config",
            "--preset",
            "quality",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    f = tmp_path / "quality.toml"
    f.write_text(text)
    assert (
        cli_config("--config", str(f))
        == uwcore.pipeline_config(config=f)
        == uwcore.pipeline_config(preset="quality")
    )


def test_bad_settings_name_the_key():
    with pytest.raises(uwcore.InvalidParameterError, match="matcher.colour"):
        uwcore.pipeline_config(config={"matcher": {"colour": "red"}})
    with pytest.raises(uwcore.InvalidParameterError, match="no_such_setting"):
        uwcore.pipeline_config(no_such_setting=1)
    with pytest.raises(uwcore.InvalidParameterError, match="fast, balanced, quality"):
        uwcore.pipeline_config(preset="turbo")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene")
    uwcore.render_scene(
        "fish",
        depth_m=0.6,
        pattern="wave",
        bubbles="much-near",
        seed=5,
        size=(320, 240),
        supersample=1,
        out=out,
    )
    return uwcore.load_scene_dir(out)


def test_masks_given_are_used(scene):
    # Property (the bug of issue 23): masks passed to reconstruct are the masks matched with
    # (summary mask "given", IoU 1 against themselves), with the default settings and with
    # texture="raw"; mask="none" matches the whole image (no mask used), and mask="given"
    # without masks is an error that says what to pass.
    r = uwcore.reconstruct(
        scene.rig,
        scene.left,
        scene.right,
        scene.left_mask,
        scene.right_mask,
        "sgm",
        depth_range_m=(0.4, 0.9),
        texture="raw",
        mesh=False,
    )
    s = json.loads(r.summary_json)
    assert s["mask"] == "given" and r.mask_iou == pytest.approx(1.0)
    assert r.rectified_mask is not None and r.truth_mask is not None
    assert np.array_equal(r.rectified_mask, r.truth_mask)
    n = uwcore.reconstruct(
        scene.rig,
        scene.left,
        scene.right,
        scene.left_mask,
        depth_range_m=(0.4, 0.9),
        texture="raw",
        mesh=False,
        mask="none",
    )
    assert json.loads(n.summary_json)["mask"] == "none" and n.rectified_mask is None
    with pytest.raises(uwcore.InvalidParameterError, match="left_mask"):
        uwcore.reconstruct(
            scene.rig, scene.left, scene.right, depth_range_m=(0.4, 0.9), mask="given"
        )
    cfg = json.loads(r.summary_json)["config"]
    assert cfg == uwcore.pipeline_config(
        matcher="sgm", depth_range_m=(0.4, 0.9), texture="raw", mesh=False
    )
