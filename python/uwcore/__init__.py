"""uwcore: Python bindings of uw, underwater active stereo.

The heavy lifting happens in Rust (`uwcore._uwcore`); this package is a thin, typed facade.
Errors raised by uw derive from :class:`UwError`; I/O errors are :class:`OSError`.
"""

from uwcore._uwcore import (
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
