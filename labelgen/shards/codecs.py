"""How each field's storage (labelgen.fields: Field.storage) is written into a sample's HDF5 group and read back.

Every dataset is chunked with an HDF5 Fletcher-32 checksum per chunk, so a changed byte fails the read of the
chunk it is in (the reader names the shard and sample) instead of decoding to garbage. Maps are chunked 128 x 128,
so a window reads only the chunks it touches.

Codecs, by storage name:
  attr        a small group attribute (name str, K float64 3x3, pose float64 4x4 or absent)
  jpeg_tiles  uint8 (nbytes,) JPEG bytes (output.jpeg_quality >= 90) of IMAGE_TILE x IMAGE_TILE tiles, plus
              <name>_tiles int64 (n, 6), the tile table (labelgen/shards/jpeg_tiles.py); a window decodes only
              the tiles it touches. Source JPEG bytes given as sample["<name>_jpeg"] are stored as one tile.
              Attribute <name>_codec says which: "source" (the input file's bytes) or "jpeg-q<quality>".
  depth       float32 (H, W) lossless, plus depth_coarse (cell centres, every 8th pixel) for pair sampling
  normal      int8 (H, W, 3) round(127 n), renormalised on read; absent when the normals were computed from
              depth (attr normal_source = "depth"): then recomputed bit for bit from the stored depth and K
  flags       uint8 (H, W) for semantic (bits 0-2, code 4 = 255), normal_valid (bit 3), stability_valid (bit 4)
  unit_uint8  uint8 (H, W) round(255 x) of a map in [0, 1], decoded x / 255 (abs error <= 0.5 / 255)
  float32     float32 (H, W[, C]) lossless, for new labels
  mask        uint8 (H, W) 0/1, decoded bool, for new labels
  points      float32 (N, ...) arrays (keypoints, keypoint_scores), optional; a window drops points outside it
"""
from __future__ import annotations

import numpy as np

from ..ops.normals import normals_from_depth
from .coarse import coarse_grid
from .encoding import pack_flags, quantise_normal, quantise_stability, unpack_flags
from .jpeg_tiles import decode_window, encode_tiles, single_tile
from .schema import COARSE_STRIDE, IMAGE_TILE, MAP_CHUNK, STABILITY_SCALE

NORMAL_REACH = 1   # pixels each side that normals_from_depth reads around a pixel

FLAG_FIELDS = ("semantic", "normal_valid", "stability_valid")
KEYPOINT_FIELDS = ("keypoints", "keypoint_scores")


def crop(array, window):
    """array[y0:y0+h, x0:x0+w] of an h5py dataset or numpy array; the whole array when window is None."""
    if window is None:
        return array[...]
    y0, x0, h, w = window
    return array[y0:y0 + h, x0:x0 + w]


def shift_K(K: np.ndarray, y0: int, x0: int) -> np.ndarray:
    """Intrinsics of a crop whose top-left corner is (y0, x0)."""
    K = K.copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    return K


def window_keypoints(xy: np.ndarray, scores: np.ndarray, window) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (N, 2) xy and scores of a window (y0, x0, h, w): shifted, those outside dropped."""
    y0, x0, h, w = window
    xy = xy - np.array([x0, y0], np.float32)
    inside = (xy[:, 0] >= 0) & (xy[:, 1] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] <= h - 1)
    return xy[inside], scores[inside]


class Codec:
    """Writes some fields of one sample into its group and reads them back.

    write(out, group, sample, names): out is the ShardWriter (compression settings, `map`/`array` helpers).
    read(group, names, window, decoded) -> {name: array}; decoded holds the fields read so far and the
    sample's cached attributes (K of the whole grid, normal_source). required(group, names): dataset names
    that must be present (labelgen verify)."""

    def write(self, out, group, sample: dict, names: tuple[str, ...]) -> None:
        raise NotImplementedError

    def read(self, group, names: tuple[str, ...], window, decoded: dict) -> dict:
        raise NotImplementedError

    def required(self, group, names: tuple[str, ...]) -> tuple[str, ...]:
        return names


class AttrCodec(Codec):
    """Read from the sample's cached attributes (the reader validates them once per process)."""

    def write(self, out, group, sample, names):
        for name in names:
            value = sample.get(name)
            if value is not None:
                group.attrs[name] = value if isinstance(value, str) else np.asarray(value, np.float64)

    def read(self, group, names, window, decoded):
        out = {}
        for name in names:
            value = decoded["attrs"].get(name)
            out[name] = value.copy() if isinstance(value, np.ndarray) else value
        if "K" in out and window is not None:
            out["K"] = shift_K(out["K"], window[0], window[1])
        return out

    def required(self, group, names):
        return ()


class JpegTilesCodec(Codec):
    """The image as JPEG tiles; the tile table is read once per process per sample (cached with the sample's
    attributes) and each read fetches the JPEG bytes in one checksummed chunk, decoding only the tiles the
    window touches."""

    def write(self, out, group, sample, names):
        for name in names:
            data = sample.get(f"{name}_jpeg")  # source bytes kept when the image was not resampled
            image = sample[name]
            group.attrs[f"{name}_codec"] = f"jpeg-q{out.jpeg_quality}" if data is None else "source"
            data, table = (encode_tiles(image, IMAGE_TILE, out.jpeg_quality) if data is None
                           else single_tile(data, image.shape[:2]))
            out.array(group, name, data)
            out.array(group, f"{name}_tiles", table)

    def read(self, group, names, window, decoded):
        out = {}
        for name in names:
            cache = decoded["attrs"]
            table = cache.get(f"{name}_tiles")
            if table is None:
                table = cache[f"{name}_tiles"] = group[f"{name}_tiles"][...]
            out[name] = decode_window(group[name][...], table, window or (0, 0, *cache["hw"]))
        return out

    def required(self, group, names):
        return names + tuple(f"{name}_tiles" for name in names)


class DepthCodec(Codec):
    """Reads the window grown by NORMAL_REACH (clipped to the grid) and keeps it in `decoded` as
    "<name>_grown" = (array, (ya, xa)): normals computed from depth are recomputed from it, so a window reads
    the depth chunks once."""

    def write(self, out, group, sample, names):
        for name in names:
            depth = np.asarray(sample[name], np.float32)
            out.map(group, name, depth)
            out.array(group, f"{name}_coarse", np.ascontiguousarray(coarse_grid(depth, COARSE_STRIDE)))

    def read(self, group, names, window, decoded):
        out = {}
        for name in names:
            dataset = group[name]
            y0, x0, h, w = window if window is not None else (0, 0, *dataset.shape)
            ya, xa, yb, xb = grown_box(dataset.shape, (y0, x0, h, w), NORMAL_REACH)
            grown = dataset[ya:yb, xa:xb]
            decoded[f"{name}_grown"] = grown, (ya, xa)
            out[name] = grown[y0 - ya:y0 - ya + h, x0 - xa:x0 - xa + w]  # a view: no copy
        return out

    def required(self, group, names):
        return names + tuple(f"{name}_coarse" for name in names)


def grown_box(hw: tuple[int, int], window: tuple[int, int, int, int], margin: int) -> tuple[int, int, int, int]:
    """(ya, xa, yb, xb): the window (y0, x0, h, w) grown by `margin` pixels each side, clipped to the (H, W) grid."""
    y0, x0, h, w = window
    return max(y0 - margin, 0), max(x0 - margin, 0), min(y0 + h + margin, hw[0]), min(x0 + w + margin, hw[1])


class NormalCodec(Codec):
    def write(self, out, group, sample, names):
        if sample.get("normal_source") == "depth":
            group.attrs["normal_source"] = "depth"  # exactly recomputable from the stored depth and K
            return
        for name in names:
            out.map(group, name, quantise_normal(sample[name]))

    def read(self, group, names, window, decoded):
        if decoded["attrs"].get("normal_source") == "depth":
            normal = _normals_from_stored_depth(*decoded["depth_grown"], decoded["depth"].shape, decoded["attrs"]["K"],
                                                window)
            return {name: normal for name in names}
        out = {}
        for name in names:
            normal = crop(group[name], window).astype(np.float32)
            norm = np.sqrt((normal * normal).sum(-1))
            valid = decoded.get("normal_valid", norm > 0)
            normal *= np.where(valid & (norm > 0), 1.0 / np.maximum(norm, 1e-12), 0.0)[..., None]
            out[name] = normal
        return out

    def required(self, group, names):
        return () if group.attrs.get("normal_source") == "depth" else names


def _normals_from_stored_depth(grown: np.ndarray, origin: tuple[int, int], hw: tuple[int, int], K: np.ndarray,
                               window) -> np.ndarray:
    """Normals computed from depth at write time are recomputed, bit for bit, from the stored depth of the
    window grown by the kernel's 1-pixel reach (DepthCodec reads it; clipped to the image, whose border pixels
    are invalid). grown: that depth, whose top-left pixel is `origin` (ya, xa); hw: the window's (h, w)."""
    ya, xa = origin
    y0, x0 = (window[0], window[1]) if window is not None else (0, 0)
    normal, _ = normals_from_depth(grown[None], shift_K(K, ya, xa)[None])
    return normal[0, y0 - ya:y0 - ya + hw[0], x0 - xa:x0 - xa + hw[1]]  # a view: no copy


class FlagsCodec(Codec):
    """One byte per pixel for the class and both masks: each HDF5 dataset costs a compression pass."""

    def write(self, out, group, sample, names):
        if set(names) != set(FLAG_FIELDS):
            raise ValueError(f"the flags byte holds exactly {FLAG_FIELDS}, not {names}")
        out.map(group, "flags", pack_flags(*(sample[name] for name in FLAG_FIELDS)))

    def read(self, group, names, window, decoded):
        return dict(zip(FLAG_FIELDS, unpack_flags(crop(group["flags"], window))))

    def required(self, group, names):
        return ("flags",)


class UnitUint8Codec(Codec):
    def write(self, out, group, sample, names):
        for name in names:
            out.map(group, name, quantise_stability(sample[name]))

    def read(self, group, names, window, decoded):
        return {name: np.divide(crop(group[name], window), np.float32(STABILITY_SCALE), dtype=np.float32)
                for name in names}


class Float32Codec(Codec):
    def write(self, out, group, sample, names):
        for name in names:
            out.map(group, name, np.asarray(sample[name], np.float32))

    def read(self, group, names, window, decoded):
        return {name: crop(group[name], window) for name in names}


class MaskCodec(Codec):
    def write(self, out, group, sample, names):
        for name in names:
            out.map(group, name, np.asarray(sample[name], bool).view(np.uint8))

    def read(self, group, names, window, decoded):
        return {name: crop(group[name], window).astype(bool) for name in names}


class PointsCodec(Codec):
    """keypoints (N, 2) and keypoint_scores (N,), stored together when the keypoints stage ran."""

    def write(self, out, group, sample, names):
        if sample.get("keypoints") is None:
            return
        out.array(group, "keypoints", np.asarray(sample["keypoints"], np.float32).reshape(-1, 2))
        out.array(group, "keypoint_scores", np.asarray(sample["keypoint_scores"], np.float32))

    def read(self, group, names, window, decoded):
        if "keypoints" not in group:
            return {}
        xy, scores = group["keypoints"][...], group["keypoint_scores"][...]
        if window is not None:
            xy, scores = window_keypoints(xy, scores, window)
        return {"keypoints": xy, "keypoint_scores": scores}

    def required(self, group, names):
        return ()


# read order: attributes and flags first (normal's renormalisation uses normal_valid)
CODECS: dict[str, Codec] = {
    "attr": AttrCodec(), "jpeg_tiles": JpegTilesCodec(), "depth": DepthCodec(), "flags": FlagsCodec(),
    "normal": NormalCodec(), "unit_uint8": UnitUint8Codec(), "float32": Float32Codec(), "mask": MaskCodec(),
    "points": PointsCodec(),
}


def stored_groups(fields) -> list[tuple[Codec, tuple[str, ...]]]:
    """(codec, the names of its fields) for every stored field of `fields`, in CODECS order."""
    by_storage: dict[str, list[str]] = {}
    for field in fields:
        if field.storage != "derived":
            if field.storage not in CODECS:
                raise ValueError(f"field {field.name!r}: unknown storage {field.storage!r}; one of {list(CODECS)}")
            by_storage.setdefault(field.storage, []).append(field.name)
    return [(CODECS[s], tuple(by_storage[s])) for s in CODECS if s in by_storage]


def map_chunks(array: np.ndarray) -> tuple[int, ...]:
    return (min(MAP_CHUNK, array.shape[0]), min(MAP_CHUNK, array.shape[1])) + array.shape[2:]

