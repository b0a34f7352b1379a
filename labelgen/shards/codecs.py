"""How each field's storage (labelgen.fields: Field.storage) is written into a sample's HDF5 group and read back.

Every dataset is chunked with an HDF5 Fletcher-32 checksum per chunk, so a changed byte fails the read of the
chunk it is in (the reader names the shard and sample) instead of decoding to garbage. Maps are chunked 128 x 128,
so a window reads only the chunks it touches.

Codecs, by storage name:
  attr        a small group attribute (name str, K float64 3x3, pose float64 4x4 or absent)
  jpeg        uint8 (nbytes,) JPEG bytes (output.jpeg_quality >= 90), decoded to RGB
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

import cv2
import numpy as np

from ..ops.normals import normals_from_depth
from .coarse import coarse_grid
from .encoding import pack_flags, quantise_normal, quantise_stability, unpack_flags
from .schema import COARSE_STRIDE, MAP_CHUNK, STABILITY_SCALE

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


def encode_jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    """RGB uint8 (H, W, 3) -> JPEG bytes as uint8 (n,)."""
    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("OpenCV failed to encode a JPEG")
    return data.reshape(-1)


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


class JpegCodec(Codec):
    def write(self, out, group, sample, names):
        for name in names:
            data = sample.get(f"{name}_jpeg")  # source bytes kept when the image was not resampled
            out.array(group, name, encode_jpeg(sample[name], out.jpeg_quality) if data is None else data)

    def read(self, group, names, window, decoded):
        out = {}
        for name in names:
            image = cv2.imdecode(group[name][...], cv2.IMREAD_COLOR)
            if image is None:
                raise ValueError(f"{name}: stored JPEG bytes do not decode")
            out[name] = np.ascontiguousarray(crop(image[..., ::-1], window))
        return out


class DepthCodec(Codec):
    def write(self, out, group, sample, names):
        for name in names:
            depth = np.asarray(sample[name], np.float32)
            out.map(group, name, depth)
            out.array(group, f"{name}_coarse", np.ascontiguousarray(coarse_grid(depth, COARSE_STRIDE)))

    def read(self, group, names, window, decoded):
        return {name: crop(group[name], window) for name in names}

    def required(self, group, names):
        return names + tuple(f"{name}_coarse" for name in names)


class NormalCodec(Codec):
    def write(self, out, group, sample, names):
        if sample.get("normal_source") == "depth":
            group.attrs["normal_source"] = "depth"  # exactly recomputable from the stored depth and K
            return
        for name in names:
            out.map(group, name, quantise_normal(sample[name]))

    def read(self, group, names, window, decoded):
        if decoded["attrs"].get("normal_source") == "depth":
            return {name: _normals_from_stored_depth(group["depth"], decoded["attrs"]["K"], window) for name in names}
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


def _normals_from_stored_depth(depth_ds, K: np.ndarray, window) -> np.ndarray:
    """Normals computed from depth at write time are recomputed, bit for bit, from the stored depth: the
    window grown by the kernel's 1-pixel reach (clipped to the image, whose border pixels are invalid)."""
    H, W = depth_ds.shape
    y0, x0, h, w = window if window is not None else (0, 0, H, W)
    ya, xa, yb, xb = max(y0 - 1, 0), max(x0 - 1, 0), min(y0 + h + 1, H), min(x0 + w + 1, W)
    normal, _ = normals_from_depth(depth_ds[ya:yb, xa:xb][None], shift_K(K, ya, xa)[None])
    return np.ascontiguousarray(normal[0, y0 - ya:y0 - ya + h, x0 - xa:x0 - xa + w])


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
        return {name: crop(group[name], window).astype(np.float32) / np.float32(STABILITY_SCALE) for name in names}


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
    "attr": AttrCodec(), "jpeg": JpegCodec(), "depth": DepthCodec(), "flags": FlagsCodec(),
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

