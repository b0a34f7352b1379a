"""Depth maps: MegaDepth h5, npy/npz arrays, EXR, 16-bit PNG in millimetres, MoGe-2 folders, COLMAP MVS maps.

Every reader returns float32 (H, W) in the file's units with 0 = invalid. Each format is one DepthFormat entry
in DEPTH_FORMATS (its reader, its header-only size and the suffix a folder input finds it by).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np

from ..errors import InputError, SetupError, ShapeError
from . import exr, moge
from .arrays import array_header, read_array
from .images import decode_image, image_size
from .policy import check_pixels, input_file

try:  # registers the extra HDF5 compression filters (blosc, lz4, zstd ...) some dumps use
    import hdf5plugin  # noqa: F401
except ImportError:  # gzip-compressed MegaDepth files need no plugin
    pass

H5_DATASET = "depth"
DEPTH_ARRAY_NAMES = ("depth",)
MISSING_HINT = "some MegaDepth images have no depth map; drop the sample or supply one"
COLMAP_HEADER_MAX = 64  # bytes that can hold "W&H&C&"; a longer header is not COLMAP's


def _depth_file(path, *, folder: bool = False) -> Path:
    return input_file(path, what="depth folder" if folder else "depth file", missing_kind="missing_depth",
                      hint=MISSING_HINT, folder=folder)


def _open_h5(path: Path) -> h5py.File:
    _depth_file(path)
    try:
        return h5py.File(path, "r")
    except OSError as err:
        kind = "truncated_h5" if "truncated" in str(err).lower() else "unreadable_depth"
        raise InputError(f"cannot open HDF5 depth file: {err}", path=path, kind=kind,
                         hint="the download is incomplete or damaged; fetch this file again") from None


def _h5_dataset(handle: h5py.File, path: Path) -> h5py.Dataset:
    node = handle.get(H5_DATASET)
    if not isinstance(node, h5py.Dataset):
        raise InputError(f"HDF5 file has no dataset {H5_DATASET!r} (found {sorted(handle.keys())})", path=path,
                         kind="unreadable_depth", hint="MegaDepth depth files hold one dataset named 'depth'")
    return node


def read_h5_depth(path) -> np.ndarray:
    """The `depth` dataset of a MegaDepth h5 file as float32 (H, W)."""
    path = Path(path)
    with _open_h5(path) as handle:
        node = _h5_dataset(handle, path)
        check_pixels(depth_grid(node.shape, node.dtype, path), path=path, what="depth")
        _check_filters(node, path)
        try:
            data = node[()]
        except OSError as err:
            raise InputError(f"cannot read depth data: {err}", path=path, kind="truncated_h5",
                             hint="the download is incomplete or damaged; fetch this file again") from None
    return _as_2d(data, path)


def _check_filters(node: h5py.Dataset, path: Path) -> None:
    """SetupError naming the compression filter of `node` that this HDF5 library lacks (HDF5 itself reports
    it as a failed read, which looks like a damaged file)."""
    plist = node.id.get_create_plist()
    for k in range(plist.get_nfilters()):
        code, _, _, name = plist.get_filter(k)
        if not h5py.h5z.filter_avail(code):
            raise SetupError(f"dataset {H5_DATASET!r} is compressed with HDF5 filter {code} "
                             f"({name.decode(errors='replace') or 'unnamed'}), which this installation lacks",
                             path=path, hint="pip install hdf5plugin (it registers blosc, lz4, zstd, bitshuffle "
                                             "...) or re-save the file with gzip; a rerun then labels it")


def depth_grid(shape, dtype, path) -> tuple[int, int]:
    """(H, W) of a depth array of `shape` and `dtype`: singleton axes before H and after W are dropped
    ((1, 1, H, W) from torch, (H, W, 1)); ShapeError unless that leaves H x W of real numbers."""
    dims = tuple(int(n) for n in shape)
    while len(dims) > 2 and dims[0] == 1:
        dims = dims[1:]
    if len(dims) == 3 and dims[2] == 1:
        dims = dims[:2]
    dtype = np.dtype(dtype)
    if len(dims) != 2 or not (np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating)):
        raise ShapeError(f"depth must be an H x W array of real numbers, got {dtype} {tuple(shape)}", path=path,
                         hint="save one depth map per file as float32 H x W (a complex array has no depth)")
    return dims


def _as_2d(data: np.ndarray, path) -> np.ndarray:
    data = np.asarray(data)
    return data.reshape(depth_grid(data.shape, data.dtype, path)).astype(np.float32, copy=False)


def read_png16_depth(path) -> np.ndarray:
    """16-bit PNG in millimetres -> float32 metres (0 stays invalid)."""
    data = decode_image(path, cv2.IMREAD_UNCHANGED, what="depth PNG", missing_kind="missing_depth",
                        unreadable_kind="unreadable_depth")
    if data.dtype != np.uint16 or data.ndim != 2:
        raise ShapeError(f"depth PNG must be single-channel 16-bit (millimetres), got {data.dtype} {data.shape}",
                         path=path, kind="unreadable_depth")
    return data.astype(np.float32) / 1000.0


def colmap_depth_header(path) -> tuple[int, int, int]:
    """(H, W, header bytes) of a COLMAP MVS map (`NAME.geometric.bin`: the text "W&H&C&", then W*H*C
    little-endian float32), checked against input.max_pixels and against the file's size before any read."""
    path = _depth_file(path)
    with open(path, "rb") as handle:
        head = handle.read(COLMAP_HEADER_MAX)
    fields = head.split(b"&", 3)
    if len(fields) < 4 or not all(field.isdigit() for field in fields[:3]):
        raise InputError("not a COLMAP depth map: no 'W&H&C&' header", path=path, kind="unreadable_depth",
                         hint="expected COLMAP's stereo/depth_maps/NAME.geometric.bin or .photometric.bin")
    W, H, C = (int(field) for field in fields[:3])
    if C != 1 or min(W, H) < 1:
        raise ShapeError(f"COLMAP map header says {W}x{H} with {C} channels; a depth map is W x H x 1", path=path,
                         hint="a normal map (3 channels) is not a depth map; give stereo/depth_maps/")
    check_pixels((H, W), path=path, what="depth")
    header = sum(len(field) for field in fields[:3]) + 3
    expected, size = header + 4 * W * H, path.stat().st_size
    if size != expected:
        shorter = size < expected
        raise InputError(f"{size} bytes, but its {W}&{H}&{C}& header needs {expected}", path=path,
                         kind="truncated_depth" if shorter else "unreadable_depth",
                         hint="the file is cut short; rerun colmap patch_match_stereo or copy it again" if shorter
                         else "not a COLMAP depth map, or damaged; regenerate it")
    return H, W, header


def read_colmap_depth(path) -> np.ndarray:
    """A COLMAP MVS depth map as float32 (H, W). Its floats are column-major in (W, H), which is row-major
    in (H, W)."""
    path = Path(path)
    H, W, header = colmap_depth_header(path)
    with open(path, "rb") as handle:
        handle.seek(header)
        data = np.fromfile(handle, dtype="<f4", count=H * W)
    if data.size != H * W:  # the file shrank after the header check
        raise InputError("COLMAP depth map is shorter than its header says", path=path, kind="truncated_depth")
    return data.reshape(H, W).astype(np.float32, copy=False)


def sanitize_depth(depth: np.ndarray, *, path) -> np.ndarray:
    """Set non-finite and non-positive depth to 0 (invalid); InputError kind "no_valid_depth" if none is left."""
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32, copy=False)
    if not depth.any():
        raise InputError("depth map has no valid (finite, > 0) pixel", path=path, kind="no_valid_depth",
                         hint="the depth is empty, all NaN/inf or all zero; drop the sample")
    return depth


def _h5_size(path: Path) -> tuple[int, int]:
    with _open_h5(path) as handle:
        node = _h5_dataset(handle, path)
        return depth_grid(node.shape, node.dtype, path)


def _read_array_depth(path: Path) -> np.ndarray:
    return _as_2d(read_array(path, names=DEPTH_ARRAY_NAMES, what="depth"), path)


def _array_size(path: Path) -> tuple[int, int]:
    _, shape, dtype = array_header(path, names=DEPTH_ARRAY_NAMES, what="depth")
    return depth_grid(shape, dtype, path)


def _read_exr_depth(path: Path) -> np.ndarray:
    return _as_2d(exr.read_exr(path), path)


def _png16_size(path: Path) -> tuple[int, int]:
    try:
        return image_size(path)
    except InputError as err:
        raise InputError(err.message, path=path, kind="unreadable_depth") from None


def _moge_size(folder: Path) -> tuple[int, int]:
    return depth_size(folder / moge.DEPTH_FILE, "exr")


@dataclass(frozen=True)
class DepthFormat:
    """One depth format. read: path -> raw float32 (H, W); size: path -> (H, W) from metadata only, raising the
    reader's InputError kinds; suffix: how a folder input finds it (ROOT/depth/<stem><suffix>), None when it
    does not; folder: the path is a folder (MoGe), not a file."""

    read: Callable[[Path], np.ndarray]
    size: Callable[[Path], tuple[int, int]]
    suffix: str | None = None
    folder: bool = False


# a folder input tries the suffixes in this order
DEPTH_FORMATS = {
    "h5": DepthFormat(read_h5_depth, _h5_size, ".h5"),
    "npy": DepthFormat(_read_array_depth, _array_size, ".npy"),
    "npz": DepthFormat(_read_array_depth, _array_size, ".npz"),
    "exr": DepthFormat(_read_exr_depth, exr.exr_size, ".exr"),
    "png16": DepthFormat(read_png16_depth, _png16_size, ".png"),
    "moge": DepthFormat(moge.read_moge_depth, _moge_size, folder=True),
    "colmap": DepthFormat(read_colmap_depth, lambda path: colmap_depth_header(path)[:2]),
}


def _depth_format(path: Path, depth_format: str) -> DepthFormat:
    try:
        return DEPTH_FORMATS[depth_format]
    except (KeyError, TypeError):
        raise InputError(f"unknown depth format {depth_format!r}; use one of {list(DEPTH_FORMATS)}", path=path,
                         kind="bad_manifest") from None


def read_depth(path, depth_format: str) -> np.ndarray:
    """Raw depth float32 (H, W) from `path` in `depth_format` (a DEPTH_FORMATS key); see sanitize_depth."""
    path = Path(path)
    return _depth_format(path, depth_format).read(path)


def depth_size(path, depth_format: str) -> tuple[int, int]:
    """(H, W) of a depth file from metadata only (h5 dataset shape, npy/png/EXR headers).

    Raises the same InputError kinds as read_depth for missing, truncated or malformed files.
    """
    path = Path(path)
    fmt = _depth_format(path, depth_format)
    _depth_file(path, folder=fmt.folder)
    return fmt.size(path)
