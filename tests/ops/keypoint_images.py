"""Synthetic images the keypoint tests share."""
import numpy as np

SQUARE = 8


def checkerboard(h=64, w=80, square=SQUARE):
    """RGB uint8 (h, w, 3) checkerboard of square-pixel cells (grey levels 25 and 225)."""
    yy, xx = np.mgrid[0:h, 0:w]
    board = ((yy // square + xx // square) % 2 * 200 + 25).astype(np.uint8)
    return np.dstack([board] * 3)
