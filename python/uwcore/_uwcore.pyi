"""Type stubs for the native module."""

__version__: str

# --- checkerboard (crates/uw-py/src/checkerboard.rs) ---------------------------------------------
import numpy as np
import numpy.typing as npt

class CheckerboardNotFound(ValueError):
    """No complete checkerboard was found; the message says why and what to change."""

def detect_checkerboard(img: npt.NDArray[np.uint8], cols: int, rows: int) -> npt.NDArray[np.float64]:
    """Inner corners of a `cols x rows` checkerboard (e.g. 9, 6) in an 8-bit grey `(h, w)` image.

    Returns `(cols*rows, 2)` float64 `(x, y)` pixel positions, centre of the top-left pixel at
    `(0, 0)`, row-major over the corner grid (`cols` per row). When `cols + rows` is odd the first
    corner is the one whose grid cell is dark (the top-left corner of an upright OpenCV-style
    board), else the one nearest the image's top-left. Raises `CheckerboardNotFound` with the
    reason (incomplete board, no structure, low contrast).
    """
# --- end checkerboard ----------------------------------------------------------------------------
