"""uwcore: Python bindings of uw, underwater active stereo.

The heavy lifting happens in Rust (`uwcore._uwcore`); this package is a thin, typed facade that
re-exports the native module (see `_uwcore.pyi` for the typed API).

Results
    Every function that returns more than one value returns a *record*: a frozen class defined
    in Rust (`#[pyclass(frozen, get_all)]`, e.g. :class:`Reconstruction`, :class:`SceneRender`,
    :class:`ImageCalibration`) whose read-only attributes are numpy arrays, numbers, strings,
    other records or lists of them. Attribute names follow the Rust types they come from
    (``uw_pipeline::Reconstruction``: ``rectified_left``, ``rectified_mask``; scenes: ``left``,
    ``right``, ``left_mask``, ``right_mask``, ``disparity``, ``depth``; meshes: ``positions``,
    ``triangles``). ``record.to_dict()`` gives a plain dict (nested records as dicts, arrays as
    arrays); ``json.dumps(record.to_dict(), default=lambda a: a.tolist())`` makes JSON.
    Arrays are writable: change them in place (``r.disparity[...] = truth``), the attributes
    themselves cannot be rebound.

Units
    Metres in the API (``depth_m``, ``square_m``, ``baseline_m``); millimetres only in report
    figures named ``*_mm`` (``Scores.rmse_mm``, ``MiddleburyCalib.baseline_mm`` as in the file).

Errors raised by uw derive from :class:`UwError`; I/O errors are :class:`OSError`.
"""

from uwcore import _uwcore
from uwcore._uwcore import *  # noqa: F403  (the public API is the native module's; typed in _uwcore.pyi)
from uwcore._uwcore import __version__ as __version__

__all__ = sorted(name for name in dir(_uwcore) if not name.startswith("_"))
