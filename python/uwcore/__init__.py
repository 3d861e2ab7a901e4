"""uwcore: Python bindings of uw, underwater active stereo.

The heavy lifting happens in Rust (`uwcore._uwcore`); this package is a thin, typed facade.
"""

from uwcore._uwcore import __version__
from uwcore._uwcore import calibrate_camera, calibrate_stereo

__all__ = ["__version__", "calibrate_camera", "calibrate_stereo"]
