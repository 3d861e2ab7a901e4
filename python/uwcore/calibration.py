"""Calibration straight from numpy images: detect the checkerboard in every view, then calibrate.

Thin glue over :func:`uwcore.detect_checkerboard` and :func:`uwcore.calibrate_stereo`; views
where the board is missing or partial are skipped and reported with the detector's reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from uwcore._uwcore import CheckerboardNotFound, MismatchError, calibrate_stereo, detect_checkerboard


def board_points(cols: int, rows: int, square_mm: float) -> npt.NDArray[np.float64]:
    """Inner-corner positions (metres, z = 0) in the detector's row-major order."""
    s = square_mm / 1000.0
    return np.array([[c * s, r * s, 0.0] for r in range(rows) for c in range(cols)], dtype=np.float64)


def calibrate_stereo_images(
    left_images: Sequence[npt.NDArray[np.uint8]],
    right_images: Sequence[npt.NDArray[np.uint8]],
    cols: int,
    rows: int,
    square_mm: float,
    **options: Any,
) -> dict[str, Any]:
    """Stereo calibration from pairs of 8-bit grey images of a ``cols x rows`` inner-corner board.

    Returns :func:`uwcore.calibrate_stereo`'s dict plus ``"rejected"``: a list of
    ``{"view", "camera", "reason"}`` for every image whose board was not found. ``options`` go to
    :func:`uwcore.calibrate_stereo` (``fix_k3``, ``refine_intrinsics``, ...).
    """
    if len(left_images) != len(right_images):
        raise MismatchError(f"{len(left_images)} left images but {len(right_images)} right images; pass pairs")
    if not left_images:
        raise MismatchError("no images given")
    size = left_images[0].shape[:2]
    points: dict[str, list[npt.NDArray[np.float64] | None]] = {"left": [], "right": []}
    rejected: list[dict[str, Any]] = []
    for i, pair in enumerate(zip(left_images, right_images)):
        for camera, img in zip(("left", "right"), pair):
            if img.shape[:2] != size:
                raise MismatchError(
                    f"{camera} image {i} is {img.shape[1]}x{img.shape[0]} but image 0 is {size[1]}x{size[0]}"
                )
            try:
                points[camera].append(detect_checkerboard(img, cols, rows))
            except CheckerboardNotFound as e:
                points[camera].append(None)
                rejected.append({"view": i, "camera": camera, "reason": str(e)})
    result = calibrate_stereo(
        board_points(cols, rows, square_mm), points["left"], points["right"], (size[1], size[0]), **options
    )
    result["rejected"] = rejected
    return result
