"""Float EXR files through OpenCV when its build has OpenEXR, else through the OpenEXR package.

Both paths return the same thing: float32 (H, W) for one channel, (H, W, 3) in RGB order for R, G, B files.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..errors import InputError
from .policy import check_pixels, input_file

EXR_MAGIC = b"\x76\x2f\x31\x01"
EXR_HEADER_BYTES = 1 << 16  # attributes before dataWindow are small (channel lists, compression, ...)
INSTALL_HINT = "this OpenCV build has no OpenEXR; install the OpenEXR package: pip install OpenEXR"


def _cv2_handles_exr(path: Path, *, write: bool) -> bool:
    import cv2

    check = cv2.haveImageWriter if write else cv2.haveImageReader
    try:
        return bool(check(str(path)))
    except cv2.error:
        return False


def _openexr():
    try:
        import OpenEXR
    except ImportError:
        raise InputError("cannot read or write EXR files", kind="missing_dependency", hint=INSTALL_HINT) from None
    return OpenEXR


def _single_or_rgb(channels: dict, path) -> np.ndarray:
    if "RGB" in channels:
        return np.asarray(channels["RGB"], np.float32)
    if len(channels) == 1:
        return np.asarray(next(iter(channels.values())), np.float32)
    raise InputError(f"EXR has channels {sorted(channels)}; expected one channel or R, G, B", path=path,
                     kind="unreadable_depth")


def read_exr(path) -> np.ndarray:
    """float32 (H, W) or (H, W, 3) RGB. Raises InputError kind "unreadable_depth" if the file can't be read."""
    path = input_file(path, what="EXR file", missing_kind="missing_depth")
    check_pixels(exr_size(path), path=path, what="EXR image")
    if _cv2_handles_exr(path, write=False):
        import cv2

        array = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if array is None:
            raise InputError("EXR file could not be decoded", path=path, kind="unreadable_depth")
        if array.ndim == 3:
            array = cv2.cvtColor(array, cv2.COLOR_BGR2RGB)
        return array.astype(np.float32, copy=False)
    OpenEXR = _openexr()
    try:
        with OpenEXR.File(str(path)) as exr:
            channels = {name: channel.pixels for name, channel in exr.channels().items()}
    except (RuntimeError, OSError) as err:  # the binding reports damaged files as RuntimeError
        raise InputError(f"EXR file could not be decoded: {err}", path=path, kind="unreadable_depth") from None
    return _single_or_rgb(channels, path)


def write_exr(path, array: np.ndarray) -> None:
    """Write float32 (H, W) as one channel "Y" or (H, W, 3) RGB, ZIP-compressed (as OpenCV writes them)."""
    path = Path(path)
    array = np.ascontiguousarray(array, dtype=np.float32)
    if _cv2_handles_exr(path, write=True):
        import cv2

        data = cv2.cvtColor(array, cv2.COLOR_RGB2BGR) if array.ndim == 3 else array
        if not cv2.imwrite(str(path), data):
            raise InputError("could not write EXR file", path=path, kind="write_failed")
        return
    OpenEXR = _openexr()
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    channels = {"RGB": array} if array.ndim == 3 else {"Y": array}
    with OpenEXR.File(header, channels) as exr:
        exr.write(str(path))


def exr_size(path) -> tuple[int, int]:
    """(H, W) of the data window in the first header of an EXR file, parsed here from the attribute list
    (name, type, size, value; a null byte ends it): no pixels are read, no library is needed.

    Raises InputError kind "unreadable_depth" when the header is not an EXR header with a dataWindow.
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            head = handle.read(EXR_HEADER_BYTES)
    except OSError as err:
        raise InputError(f"EXR header could not be read: {err}", path=path, kind="unreadable_depth") from None
    if not head.startswith(EXR_MAGIC):
        raise InputError("not an EXR file (unknown header)", path=path, kind="unreadable_depth")
    at = 8  # magic and version
    while at < len(head) and head[at] != 0:
        name_end = head.find(b"\0", at)
        type_end = head.find(b"\0", name_end + 1)
        if name_end < 0 or type_end < 0 or type_end + 5 > len(head):
            break
        (size,) = struct.unpack("<i", head[type_end + 1:type_end + 5])
        if size < 0:
            break
        value = head[type_end + 5:type_end + 5 + size]
        if head[at:name_end] == b"dataWindow" and head[name_end + 1:type_end] == b"box2i" and len(value) == 16:
            x0, y0, x1, y1 = struct.unpack("<4i", value)
            if x1 >= x0 and y1 >= y0:
                return y1 - y0 + 1, x1 - x0 + 1
            break
        at = type_end + 5 + size
    raise InputError("EXR header holds no valid dataWindow", path=path, kind="unreadable_depth",
                     hint="the file is damaged or incomplete; export it again")
