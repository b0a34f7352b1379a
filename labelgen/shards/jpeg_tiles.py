"""An RGB image as a grid of independent JPEG tiles, so that a window decodes only the tiles it touches.

A 400 x 400 window of a 1024 x 768 image touches about 17 of its 48 tiles of 128 x 128, a third of the pixels
(benchmarks/pair_loading.py). Tile edges fall on multiples of 16, the JPEG MCU of 4:2:0 chroma, so tiling
changes the pixels only where the decoder's chroma upsampling meets a tile edge, well inside JPEG's loss.

The tile table is int64 (n, 6): y0, x0, h, w of each tile on the image grid, then start and stop of its bytes
in the concatenated JPEG data. A table of one tile (0, 0, H, W, 0, nbytes) holds a plain JPEG of the image.
"""
from __future__ import annotations

import cv2
import numpy as np

# the run's decoding (EXIF orientation ignored: intrinsics refer to the stored pixel grid; source bytes may
# carry the tag), so stored source bytes decode to the pixels that were labelled
from ..io.images import DECODE_FLAGS

TABLE_COLUMNS = ("y0", "x0", "h", "w", "start", "stop")


def tile_boxes(hw: tuple[int, int], tile: int) -> np.ndarray:
    """(n, 4) int64 y0, x0, h, w of the tile x tile grid over an (H, W) image, row-major; edge tiles are cut."""
    H, W = hw
    ys, xs = np.meshgrid(np.arange(0, H, tile), np.arange(0, W, tile), indexing="ij")
    ys, xs = ys.ravel(), xs.ravel()
    return np.stack([ys, xs, np.minimum(tile, H - ys), np.minimum(tile, W - xs)], axis=1).astype(np.int64)


def encode_tiles(image: np.ndarray, tile: int, quality: int) -> tuple[np.ndarray, np.ndarray]:
    """RGB uint8 (H, W, 3) -> (JPEG bytes of every tile, concatenated, uint8 (nbytes,), tile table (n, 6))."""
    bgr = cv2.cvtColor(np.asarray(image, np.uint8), cv2.COLOR_RGB2BGR)
    boxes = tile_boxes(bgr.shape[:2], tile)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    blobs = []
    for y0, x0, h, w in boxes.tolist():
        ok, data = cv2.imencode(".jpg", bgr[y0:y0 + h, x0:x0 + w], params)
        if not ok:
            raise RuntimeError("OpenCV failed to encode a JPEG tile")
        blobs.append(data.reshape(-1))
    sizes = np.array([blob.size for blob in blobs], np.int64)
    stops = np.cumsum(sizes)
    return np.concatenate(blobs), np.concatenate([boxes, np.stack([stops - sizes, stops], axis=1)], axis=1)


def single_tile(data: bytes | np.ndarray, hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """JPEG bytes of a whole (H, W) image as a one-tile table (stored as they are, no re-encoding)."""
    data = np.frombuffer(data, np.uint8) if isinstance(data, bytes) else np.asarray(data, np.uint8).reshape(-1)
    return data, np.array([[0, 0, hw[0], hw[1], 0, data.size]], np.int64)


def decode_window(data: np.ndarray, table: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
    """RGB uint8 (h, w, 3) of the window (y0, x0, h, w), decoding only the tiles it touches.

    Raises OSError (the reader names the shard and sample) when a tile does not decode to its table's size or
    the tiles leave part of the window uncovered: stored bytes that passed their checksum but are not the
    image's, never garbage pixels."""
    y0, x0, h, w = window
    ty, tx, th, tw = table[:, 0], table[:, 1], table[:, 2], table[:, 3]
    hit = (ty < y0 + h) & (ty + th > y0) & (tx < x0 + w) & (tx + tw > x0)
    out = np.empty((h, w, 3), np.uint8)
    covered = 0
    for ty, tx, th, tw, start, stop in table[hit].tolist():
        tile = cv2.imdecode(data[start:stop], DECODE_FLAGS)
        if tile is None or tile.shape != (th, tw, 3):
            got = "nothing" if tile is None else "x".join(map(str, tile.shape))
            raise OSError(f"the JPEG tile at y={ty}, x={tx} decodes to {got}, not {th}x{tw}x3")
        ya, yb, xa, xb = max(ty, y0), min(ty + th, y0 + h), max(tx, x0), min(tx + tw, x0 + w)
        out[ya - y0:yb - y0, xa - x0:xb - x0] = tile[ya - ty:yb - ty, xa - tx:xb - tx]
        covered += (yb - ya) * (xb - xa)
    if covered != h * w:
        raise OSError(f"the JPEG tiles cover {covered} of the window's {h * w} pixels")
    return cv2.cvtColor(out, cv2.COLOR_BGR2RGB, dst=out)
