"""Flat-port refraction, built-in rigs and the depth-dependent calibration analysis."""

import numpy as np
import pytest

import uwcore


def housing(gap: float = 0.02) -> uwcore.Housing:
    cam = uwcore.PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5, [-0.1, 0.02, 0.0, 0.0, 0.0])
    n_water = uwcore.water_index(35.0, 15.0, 550.0)
    return uwcore.Housing(cam, uwcore.FlatPort(gap, 0.01, 1.49, n_water))


def test_project_of_backproject_returns_the_pixel() -> None:
    # Property: exact projection of points on back-projected rays returns the pixel (< 1e-6 px).
    h = housing()
    rng = np.random.default_rng(1)
    px = np.vstack([rng.uniform([0, 0], [639, 479], size=(300, 2)), [[0, 0], [639, 479]]])
    rays = h.backproject(px)
    origins, dirs = rays.origins, rays.directions
    depth = rng.uniform(0.2, 3.0, size=(len(px), 1))
    points = origins + dirs * (depth - origins[:, 2:]) / dirs[:, 2:]
    assert np.max(np.abs(h.project(points) - px)) < 1e-6


def test_refraction_narrows_the_field_and_port_none_is_pinhole() -> None:
    # Property: behind a port an off-axis point images farther from the centre than in air
    # (water narrows the field), and without a port Housing equals PinholeCamera to 1e-12 px.
    h = housing()
    p = np.array([[0.3, 0.0, 1.0]])
    air = uwcore.Housing(h.camera)
    assert h.project(p)[0, 0] > air.project(p)[0, 0] + 10.0
    assert np.allclose(air.project(p), h.camera.project(p), atol=1e-12, rtol=0)
    assert np.isnan(h.project(np.array([[0.0, 0.0, -1.0]]))).all()


def test_bad_port_raises_naming_the_field() -> None:
    with pytest.raises(uwcore.InvalidParameterError, match="glass_thickness_m"):
        uwcore.FlatPort(0.01, -0.01, 1.49, 1.333)
    with pytest.raises(uwcore.InvalidParameterError, match="normal"):
        uwcore.FlatPort(0.01, 0.01, 1.49, 1.333, normal=[0.0, 0.0, -1.0])
    with pytest.raises(uwcore.InvalidParameterError, match="pool"):
        uwcore.builtin_rig("pool")


def test_builtin_rigs_and_analysis() -> None:
    # Property: the analysis of the housing rig at its calibration depth is below 0.05 % depth
    # error, grows away from it, and yields a depth-tagged calibration; the tank rig (50 mm air
    # gap) is worse than the housing rig (5 mm).
    phys = uwcore.rig_physical("housing")
    assert phys.left.port.lens_to_glass_m == pytest.approx(0.005)
    a = uwcore.analyze_refraction(
        uwcore.builtin_rig("housing"), 0.6, (0.4, 0.8), 0.2, recommend=False
    )
    rows = {round(r.depth_m, 3): r for r in a.rows}
    assert rows[0.6].depth_error_percent < 0.05
    assert rows[0.4].depth_error_percent > 2 * rows[0.6].depth_error_percent
    assert a.calibration.depth_m == 0.6 and a.recommended_calib_depth_m is None
    t = uwcore.analyze_refraction("tank", 0.6, (0.4, 0.8), 0.2, recommend=True)
    assert t.max_depth_error_percent > 3 * a.max_depth_error_percent
    assert t.recommended_calib_depth_m is not None and 0.4 <= t.recommended_calib_depth_m <= 0.8
