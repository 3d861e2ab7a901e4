"""uwcore: Python bindings of uw, underwater active stereo.

The heavy lifting happens in Rust (`uwcore._uwcore`); this package is a thin, typed facade that
re-exports the native module (see `_uwcore.pyi` for the typed API).
Errors raised by uw derive from :class:`UwError`; I/O errors are :class:`OSError`.
"""

from uwcore import _uwcore
from uwcore._uwcore import *  # noqa: F403  (the public API is the native module's; typed in _uwcore.pyi)
from uwcore._uwcore import __version__

__all__ = sorted(name for name in dir(_uwcore) if not name.startswith("_"))

from uwcore.calibration import board_points, calibrate_stereo_images  # noqa: E402

__all__ += ["board_points", "calibrate_stereo_images"]
