"""uwcore: Python bindings of uw, underwater active stereo.

The heavy lifting happens in Rust (`uwcore._uwcore`); this package is a thin, typed facade.
Errors raised by uw derive from :class:`UwError`; I/O errors are :class:`OSError`.
"""

from uwcore._uwcore import (
    FlatPort,
    Housing,
    analyze_refraction,
    builtin_rig,
    rig_physical,
    water_index,
    FormatError,
    InvalidParameterError,
    MismatchError,
    NumericalError,
    PinholeCamera,
    Rig,
    StereoCalibration,
    UwError,
    __version__,
    sgm,
)

__all__ = [
    "FlatPort",
    "Housing",
    "analyze_refraction",
    "builtin_rig",
    "rig_physical",
    "water_index",
    "FormatError",
    "InvalidParameterError",
    "MismatchError",
    "NumericalError",
    "PinholeCamera",
    "Rig",
    "StereoCalibration",
    "UwError",
    "__version__",
    "sgm",
]
from uwcore._uwcore import remap, rectify_pair, rectify_points, stereo_rectify

__all__ += ["remap", "rectify_pair", "rectify_points", "stereo_rectify"]
from uwcore._uwcore import render_scene

__all__ += ["render_scene"]
