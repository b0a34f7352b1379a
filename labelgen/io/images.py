"""Image files: full decode to RGB uint8, and the size from the file header alone (for cheap indexing)."""
from __future__ import annotations

import io
import struct
import warnings

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from ..errors import InputError
from .policy import check_pixels, input_file

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SOI = b"\xff\xd8"
# SOF0..SOF15 carry the frame size; C4 (DHT), C8 (JPG extension) and CC (DAC) share the range but do not
JPEG_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
JPEG_STANDALONE_MARKERS = frozenset(range(0xD0, 0xDA)) | {0x01}
MISSING_HINT = "check the data root and the manifest's relative paths"
DAMAGED_HINT = "the file is damaged or incomplete; download or export it again"


def _unreadable(path, message: str) -> InputError:
    return InputError(message, path=path, kind="unreadable_image", hint=DAMAGED_HINT)


def _jpeg_size(handle) -> tuple[int, int] | None:
    """(H, W) from the first SOF segment of an open JPEG positioned after SOI; None if there is none."""
    while True:
        byte = handle.read(1)
        if not byte:
            return None
        if byte != b"\xff":
            continue
        marker = handle.read(1)
        while marker == b"\xff":  # fill bytes
            marker = handle.read(1)
        if not marker:
            return None
        code = marker[0]
        if code in JPEG_STANDALONE_MARKERS or code == 0x00:
            continue
        length_bytes = handle.read(2)
        if len(length_bytes) < 2:
            return None
        (length,) = struct.unpack(">H", length_bytes)
        if code in JPEG_SOF_MARKERS:
            frame = handle.read(5)
            if len(frame) < 5:
                return None
            _, height, width = struct.unpack(">BHH", frame)
            return height, width
        if code == 0xDA:  # start of scan before any frame header: malformed
            return None
        handle.seek(length - 2, 1)


def _jpeg_png_size(handle) -> tuple[int, int] | None:
    """(H, W) from the PNG IHDR or the JPEG SOF of an open file positioned at its start; None for another
    format or a header without a valid frame size."""
    head = handle.read(24)
    if head.startswith(PNG_SIGNATURE) and len(head) == 24 and head[12:16] == b"IHDR":
        width, height = struct.unpack(">II", head[16:24])
        size = (height, width)
    elif head.startswith(JPEG_SOI):
        handle.seek(2)
        size = _jpeg_size(handle)
    else:
        return None
    return size if size is not None and min(size) > 0 else None


def image_size(path) -> tuple[int, int]:
    """(H, W) of a JPEG or PNG read from its header only (JPEG SOF / PNG IHDR), without decoding pixels.

    Raises InputError kind "missing_image", "unreadable_image", "not_a_file" or "outside_root".
    """
    path = input_file(path, what="image file", missing_kind="missing_image", hint=MISSING_HINT)
    try:
        with path.open("rb") as handle:
            if not handle.read(8).startswith((PNG_SIGNATURE, JPEG_SOI)):
                raise _unreadable(path, "not a JPEG or PNG file (unknown header)")
            handle.seek(0)
            size = _jpeg_png_size(handle)
    except OSError as err:
        raise _unreadable(path, f"cannot open image: {err}") from None
    if size is None:
        raise _unreadable(path, "image header holds no valid frame size")
    return size


def _header_size(data: bytes, path) -> tuple[int, int] | None:
    """(H, W) of encoded image bytes from the header alone: JPEG / PNG parsed here, other formats through
    Pillow's lazy open (which reads no pixels); None when neither knows the format."""
    if data.startswith((PNG_SIGNATURE, JPEG_SOI)):
        return _jpeg_png_size(io.BytesIO(data))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as image:
                width, height = image.size
    except Image.DecompressionBombError as err:
        raise InputError(f"image is larger than Pillow's decompression-bomb limit: {err}", path=path,
                         kind="too_many_pixels") from None
    except (OSError, UnidentifiedImageError, ValueError):
        return None
    return height, width


def _is_complete(data: bytes) -> bool:
    """False for JPEG/PNG bytes cut short: no EOI after the last scan, or no IEND chunk."""
    if data.startswith(JPEG_SOI):
        # entropy-coded data stuffs 0xFF as FF00, so an FFD9 after the last SOS is the real end of image
        return data.rfind(b"\xff\xd9") > data.rfind(b"\xff\xda") >= 0
    if data.startswith(PNG_SIGNATURE):
        return data.rfind(b"IEND") > 0
    return True


# how the image is decoded everywhere (the run and the shard reader): EXIF orientation ignored, as the
# intrinsics of SfM models refer to the stored pixel grid
DECODE_FLAGS = cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION


def decode_image(path, flags: int, *, what: str, missing_kind: str, unreadable_kind: str) -> np.ndarray:
    """cv2.imdecode(bytes of `path`, flags), the file checked first (input_file) and its header size against
    the pixel limit; decoding bytes, unlike cv2.imread, prints no OpenCV warnings on bad files.

    Raises InputError kinds `missing_kind`, `unreadable_kind` (undecodable or truncated), "too_many_pixels",
    "not_a_file", "outside_root".
    """
    return decode_image_file(path, flags, what=what, missing_kind=missing_kind, unreadable_kind=unreadable_kind)[0]


def decode_image_file(path, flags: int, *, what: str, missing_kind: str,
                      unreadable_kind: str) -> tuple[np.ndarray, bytes]:
    """decode_image, plus the file's bytes (which decode with `flags` to the returned array)."""
    path = input_file(path, what=what, missing_kind=missing_kind, hint=MISSING_HINT)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot read {what}: {err}", path=path, kind=unreadable_kind) from None
    size = _header_size(data, path)
    if size is not None:
        check_pixels(size, path=path, what=what)
    if not _is_complete(data):
        raise InputError(f"{what} is truncated (no end-of-image marker)", path=path, kind=unreadable_kind,
                         hint=DAMAGED_HINT)
    array = cv2.imdecode(np.frombuffer(data, np.uint8), flags) if data else None
    if array is None or array.size == 0:
        raise InputError(f"{what} could not be decoded", path=path, kind=unreadable_kind, hint=DAMAGED_HINT)
    if size is None:  # a format whose header neither we nor Pillow read (Radiance HDR, PFM): checked late
        check_pixels(array.shape[:2], path=path, what=what)
    elif array.shape[:2] != size:
        raise InputError(f"decoded size {array.shape[:2]} differs from the header size {size}", path=path,
                         kind=unreadable_kind, hint=DAMAGED_HINT)
    return array, data


def read_image(path) -> np.ndarray:
    """Decode an image file to RGB uint8 (H, W, 3), on the file's stored pixel grid (EXIF orientation ignored,
    as the intrinsics of SfM models refer to the stored grid).

    Raises InputError kind "missing_image", "unreadable_image" for corrupt or truncated files, or as
    decode_image.
    """
    return read_image_file(path)[0]


def read_image_file(path) -> tuple[np.ndarray, bytes | None]:
    """read_image, plus the file's bytes when it is a JPEG (None otherwise): they decode with DECODE_FLAGS
    to exactly the returned pixels, so a shard can store them instead of re-encoding. Same errors."""
    bgr, data = decode_image_file(path, DECODE_FLAGS, what="image file", missing_kind="missing_image",
                                  unreadable_kind="unreadable_image")
    if bgr.ndim != 3:
        raise _unreadable(path, "image could not be decoded")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), data if data.startswith(JPEG_SOI) else None
