"""uwcore: Python bindings of uw, underwater active stereo.

The heavy lifting happens in Rust (`uwcore._uwcore`); this package is a thin, typed facade.
"""

from uwcore._uwcore import __version__
from uwcore._uwcore import remap, rectify_pair, rectify_points, stereo_rectify

__all__ = ["__version__"]
__all__ += ["remap", "rectify_pair", "rectify_points", "stereo_rectify"]
