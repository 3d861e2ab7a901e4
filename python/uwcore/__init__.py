"""uwcore: Python bindings of uw, underwater active stereo.

The heavy lifting happens in Rust (`uwcore._uwcore`); this package is a thin, typed facade.
"""

from uwcore._uwcore import __version__
from uwcore._uwcore import CheckerboardNotFound, detect_checkerboard

__all__ = ["__version__"]
__all__ += ["CheckerboardNotFound", "detect_checkerboard"]
