"""uwcore.detect_checkerboard on small numpy-rendered boards."""

import numpy as np
import pytest

import uwcore
from uwcore import CheckerboardNotFound, detect_checkerboard


def board(square: int = 24, x0: int = 40, y0: int = 30, w: int = 360, h: int = 260) -> np.ndarray:
    """An axis-aligned 10x7-square board (top-left square black), 3x3 box-blurred."""
    yy, xx = np.mgrid[0:h, 0:w]
    bx, by = (xx - x0) // square, (yy - y0) // square
    on = (bx >= 0) & (bx < 10) & (by >= 0) & (by < 7)
    img = np.where(on & ((bx + by) % 2 == 0), 25.0, 225.0)
    pad = np.pad(img, 1, mode="edge")
    img = sum(pad[dy : dy + h, dx : dx + w] for dy in range(3) for dx in range(3)) / 9.0
    return np.round(img).astype(np.uint8)


def test_corners_are_row_major_from_the_top_left_within_0_1_px() -> None:
    # Inner corner (c, r) lies at (x0 + 24 (c+1) - 0.5, y0 + 24 (r+1) - 0.5).
    pts = detect_checkerboard(board(), 9, 6)
    assert pts.shape == (54, 2) and pts.dtype == np.float64
    c, r = np.meshgrid(np.arange(9), np.arange(6))
    truth = np.stack([40 + 24 * (c.ravel() + 1) - 0.5, 30 + 24 * (r.ravel() + 1) - 0.5], axis=1)
    assert np.abs(pts - truth).max() < 0.1


def test_cropped_board_raises_with_the_count_found() -> None:
    img = board()[:, :200]  # right part of the board cut off
    with pytest.raises(CheckerboardNotFound, match="of 54 corners"):
        detect_checkerboard(img, 9, 6)


def test_blank_image_raises_low_contrast_and_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="low contrast"):
        detect_checkerboard(np.full((240, 320), 50, np.uint8), 9, 6)


def test_non_contiguous_input_is_accepted() -> None:
    # A strided view (every pixel, transposed twice) gives the same corners as the copy.
    img = board()
    view = np.asfortranarray(img)
    assert np.array_equal(detect_checkerboard(view, 9, 6), detect_checkerboard(img, 9, 6))


def test_exported_from_the_package() -> None:
    assert uwcore.detect_checkerboard is detect_checkerboard
