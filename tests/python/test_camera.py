"""PinholeCamera, Rig and error classes."""

import json

import numpy as np
import pytest

import uwcore


def camera() -> uwcore.PinholeCamera:
    return uwcore.PinholeCamera(
        640, 480, 500.0, 502.0, 320.5, 239.0, [-0.2, 0.05, 0.001, -0.0005, 0.0]
    )


def test_project_of_backproject_returns_the_pixel() -> None:
    # Property: projecting a point on a back-projected ray returns the pixel within 1e-8 px.
    cam = camera()
    rng = np.random.default_rng(3)
    px = rng.uniform([0, 0], [639, 479], size=(200, 2))
    rays = cam.backproject(px)
    back = cam.project(rays * 2.0)
    assert np.max(np.abs(back - px)) < 1e-8


def test_points_behind_the_camera_are_nan_and_bad_shapes_raise() -> None:
    cam = camera()
    out = cam.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    assert np.isnan(out[0]).all() and np.allclose(out[1], [320.5, 239.0])
    with pytest.raises(uwcore.InvalidParameterError):
        cam.project(np.zeros((3, 2)))


def test_nan_parameters_raise_naming_the_field() -> None:
    with pytest.raises(uwcore.InvalidParameterError, match="camera.fx"):
        uwcore.PinholeCamera(640, 480, float("nan"), 500.0, 320.0, 240.0)


def rig_json(depths: list[float]) -> str:
    cam = {"width": 640, "height": 480, "fx": 500.0, "fy": 500.0, "cx": 319.5, "cy": 239.5}
    pose = {"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "translation_m": [0.1, 0, 0]}
    cals = [{"depth_m": d, "left": cam, "right": cam, "left_from_right": pose} for d in depths]
    return json.dumps({"format": "uw-rig", "version": 1, "name": "t", "calibrations": cals})


def test_rig_round_trips_and_picks_the_nearest_depth(tmp_path) -> None:
    rig = uwcore.Rig.from_json(rig_json([0.4, 0.6, 0.8]))
    assert rig.calibration_for_depth(0.68).depth_m == pytest.approx(0.6)
    assert rig.calibration_for_depth(0.75).depth_m == pytest.approx(0.8)
    path = tmp_path / "rig.json"
    rig.save(path)
    again = uwcore.Rig.load(path)
    assert again.calibration_depths_m == [0.4, 0.6, 0.8]
    cal = again.calibration_for_depth(0.5)
    assert cal.baseline_m == pytest.approx(0.1)
    assert np.allclose(cal.left_from_right[:3, 3], [0.1, 0.0, 0.0])


def test_broken_rig_files_raise_format_errors_naming_the_problem(tmp_path) -> None:
    bad = json.loads(rig_json([0.6]))
    bad["calibrations"][0]["left"]["fx"] = -1.0
    with pytest.raises(uwcore.InvalidParameterError, match=r"calibrations\[0\]\.left\.fx"):
        uwcore.Rig.from_json(json.dumps(bad))
    p = tmp_path / "broken.json"
    p.write_text("{not json")
    with pytest.raises(uwcore.FormatError, match="broken.json"):
        uwcore.Rig.load(p)
    with pytest.raises(OSError):
        uwcore.Rig.load(tmp_path / "missing.json")
