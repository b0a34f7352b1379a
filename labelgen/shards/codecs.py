"""How each field's storage (labelgen.fields: Field.storage) is written into a sample's HDF5 group and read back.

Every dataset is chunked with an HDF5 Fletcher-32 checksum per chunk, so a changed byte fails the read of the
chunk it is in (the reader names the shard and sample) instead of decoding to garbage. Maps are chunked 128 x 128,
so a window reads only the chunks it touches.

Each codec is its own encode/decode pair, found by the storage name's codec part; what it needs to know about a
field is in the storage name ("flags[3]") or the field's own declaration (its shape, its `valid` mask), never in
a list of field names here. A codec that needs another field (normal: its mask; normals recomputed from depth)
asks the sample's SampleRead for it, which decodes it once, so no codec depends on the read order.

Codecs, by storage name:
  attr        a small group attribute (name str, K float64 3x3, pose float64 4x4 or absent)
  jpeg_tiles  uint8 (nbytes,) JPEG bytes (output.jpeg_quality >= 90) of IMAGE_TILE x IMAGE_TILE tiles, plus
              <name>_tiles int64 (n, 6), the tile table (labelgen/shards/jpeg_tiles.py); a window decodes only
              the tiles it touches. Source JPEG bytes given as sample["<name>_jpeg"] are stored as one tile.
              Attribute <name>_codec says which: "source" (the input file's bytes) or "jpeg-q<quality>".
  depth       float32 (H, W) lossless, plus <name>_coarse (cell centres, every 8th pixel) for pair sampling
  normal      int8 (H, W, 3) round(127 n), renormalised on read where the field's `valid` mask is set; absent
              when the normals were computed from depth (attr normal_source = "depth"): then recomputed bit
              for bit from the stored depth and K
  flags[B]    bit B (3..7) of the uint8 (H, W) dataset "flags": a bool mask
  flags[0:3]  bits 0-2 of "flags": the class map {0,1,2,3} (code 4 = 255); one byte holds them all
  unit_uint8  uint8 (H, W) round(255 x) of a map in [0, 1], decoded x / 255 (abs error <= 0.5 / 255)
  float32     float32 (H, W[, C]) lossless, for new labels
  mask        uint8 (H, W) 0/1, decoded bool, for new labels
  points      float32 (N, ...) arrays of one point set, optional (all or none); the set's N x 2 field is its xy,
              and a window drops the points outside it from every array of the set
"""
from __future__ import annotations

import numpy as np

from ..ops.camera import Camera
from ..ops.normals import normals_from_depth
from .coarse import coarse_grid
from .encoding import pack_flags, quantise_normal, quantise_unit, unpack_classes, unpack_mask
from .jpeg_tiles import decode_window, encode_tiles, single_tile
from .schema import COARSE_STRIDE, IMAGE_TILE, MAP_CHUNK, UNIT_SCALE

NORMAL_REACH = 1   # pixels each side that normals_from_depth reads around a pixel
FLAGS_DATASET = "flags"


def crop(array, window):
    """array[y0:y0+h, x0:x0+w] of an h5py dataset or numpy array; the whole array when window is None."""
    if window is None:
        return array[...]
    y0, x0, h, w = window
    return array[y0:y0 + h, x0:x0 + w]


def _window_origin(window) -> np.ndarray:
    """xy (float32) of a window's (y0, x0, h, w) top-left pixel."""
    return np.array([window[1], window[0]], np.float32)


def points_inside(xy: np.ndarray, window) -> np.ndarray:
    """(N,) bool: which of the points xy (N, 2) lie inside the window (y0, x0, h, w)."""
    xy = xy - _window_origin(window)
    h, w = window[2], window[3]
    return (xy[:, 0] >= 0) & (xy[:, 1] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] <= h - 1)


def window_keypoints(xy: np.ndarray, scores: np.ndarray, window) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (N, 2) xy and scores of a window (y0, x0, h, w): shifted, those outside dropped."""
    inside = points_inside(xy, window)
    return xy[inside] - _window_origin(window), scores[inside]


class SampleRead:
    """What the codecs reading one sample share: its group, the window (y0, x0, h, w) or None, its cached
    attributes (K of the whole grid, normal_source, hw), and each stored field once decoded."""

    def __init__(self, group, window, attrs: dict, groups):
        self.group, self.window, self.attrs = group, window, attrs
        self._groups = groups
        self._group_of = {field.name: k for k, (_, fields) in enumerate(groups) for field in fields}
        self._decoded: dict = {}
        self._done: set[int] = set()
        self._grown: dict = {}

    def _read_group(self, k: int) -> None:
        if k not in self._done:
            codec, fields = self._groups[k]
            self._decoded.update(codec.read(self, fields))
            self._done.add(k)

    def field(self, name: str):
        """The decoded field `name` (decoding its codec's fields now if no codec has yet)."""
        if name not in self._decoded:
            self._read_group(self._group_of[name])
        return self._decoded[name]

    def all(self) -> dict:
        """Every stored field of the groups (an absent optional one is left out)."""
        for k in range(len(self._groups)):
            self._read_group(k)
        return self._decoded

    def grown(self, name: str, margin: int) -> tuple[np.ndarray, tuple[int, int]]:
        """(array, (ya, xa)): dataset `name` over the window grown by `margin` pixels each side (clipped to the
        grid), read once however many codecs ask; (ya, xa) is its top-left pixel."""
        key = (name, margin)
        if key not in self._grown:
            dataset = self.group[name]
            window = self.window if self.window is not None else (0, 0, *dataset.shape[:2])
            ya, xa, yb, xb = grown_box(dataset.shape[:2], window, margin)
            self._grown[key] = dataset[ya:yb, xa:xb], (ya, xa)
        return self._grown[key]

    def hw(self) -> tuple[int, int]:
        """(h, w) of what is read: the window's, or the whole grid's."""
        return tuple(self.window[2:]) if self.window is not None else tuple(self.attrs["hw"])


def storage_parts(storage: str) -> tuple[str, str | None]:
    """"flags[3]" -> ("flags", "3"); "float32" -> ("float32", None)."""
    name, bracket, rest = storage.partition("[")
    if bracket and not rest.endswith("]"):
        raise ValueError(f"storage {storage!r}: a parameter is written NAME[PARAM]")
    return name, rest[:-1] if bracket else None


class Codec:
    """Writes some fields of one sample into its group and reads them back.

    write(out, group, sample, fields): out is the ShardWriter (compression settings, `map`/`array` helpers);
    fields: the labelgen.fields.Field entries stored by this codec, in table order.
    read(sample_read, fields) -> {name: array} (SampleRead: the group, window, attributes, other fields).
    required(group, fields): dataset names that must be present (labelgen verify)."""

    def write(self, out, group, sample: dict, fields) -> None:
        raise NotImplementedError

    def read(self, sample_read: SampleRead, fields) -> dict:
        raise NotImplementedError

    def required(self, group, fields) -> tuple[str, ...]:
        return tuple(field.name for field in fields)


class AttrCodec(Codec):
    """Read from the sample's cached attributes (the reader validates them once per process)."""

    def write(self, out, group, sample, fields):
        for field in fields:
            value = sample.get(field.name)
            if value is not None:
                group.attrs[field.name] = value if isinstance(value, str) else np.asarray(value, np.float64)

    def read(self, sample_read, fields):
        out = {}
        for field in fields:
            value = sample_read.attrs.get(field.name)
            out[field.name] = value.copy() if isinstance(value, np.ndarray) else value
        window = sample_read.window
        if "K" in out and window is not None:
            out["K"] = Camera(out["K"], sample_read.attrs["hw"]).cropped(window[1], window[0], window[2:]).K
        return out

    def required(self, group, fields):
        return ()


class JpegTilesCodec(Codec):
    """The image as JPEG tiles; the tile table is read once per process per sample (cached with the sample's
    attributes) and each read fetches the JPEG bytes in one checksummed chunk, decoding only the tiles the
    window touches."""

    def write(self, out, group, sample, fields):
        for field in fields:
            name = field.name
            data = sample.get(f"{name}_jpeg")  # source bytes kept when the image was not resampled
            image = sample[name]
            group.attrs[f"{name}_codec"] = f"jpeg-q{out.jpeg_quality}" if data is None else "source"
            data, table = (encode_tiles(image, IMAGE_TILE, out.jpeg_quality) if data is None
                           else single_tile(data, image.shape[:2]))
            out.array(group, name, data)
            out.array(group, f"{name}_tiles", table)

    def read(self, sample_read, fields):
        out, cache, group = {}, sample_read.attrs, sample_read.group
        for field in fields:
            name = field.name
            table = cache.get(f"{name}_tiles")
            if table is None:
                table = cache[f"{name}_tiles"] = group[f"{name}_tiles"][...]
            out[name] = decode_window(group[name][...], table, sample_read.window or (0, 0, *cache["hw"]))
        return out

    def required(self, group, fields):
        return tuple(name for field in fields for name in (field.name, f"{field.name}_tiles"))


class DepthCodec(Codec):
    """Reads the window grown by NORMAL_REACH (SampleRead.grown): normals computed from depth are recomputed
    from that same read, so a window reads the depth chunks once."""

    def write(self, out, group, sample, fields):
        for field in fields:
            depth = np.asarray(sample[field.name], np.float32)
            out.map(group, field.name, depth)
            out.array(group, f"{field.name}_coarse", np.ascontiguousarray(coarse_grid(depth, COARSE_STRIDE)))

    def read(self, sample_read, fields):
        out = {}
        (y0, x0), (h, w) = (sample_read.window or (0, 0))[:2], sample_read.hw()
        for field in fields:
            grown, (ya, xa) = sample_read.grown(field.name, NORMAL_REACH)
            out[field.name] = grown[y0 - ya:y0 - ya + h, x0 - xa:x0 - xa + w]  # a view: no copy
        return out

    def required(self, group, fields):
        return tuple(name for field in fields for name in (field.name, f"{field.name}_coarse"))


def grown_box(hw: tuple[int, int], window: tuple[int, int, int, int], margin: int) -> tuple[int, int, int, int]:
    """(ya, xa, yb, xb): the window (y0, x0, h, w) grown by `margin` pixels each side, clipped to the (H, W) grid."""
    y0, x0, h, w = window
    return max(y0 - margin, 0), max(x0 - margin, 0), min(y0 + h + margin, hw[0]), min(x0 + w + margin, hw[1])


DEPTH_SOURCE = "depth"   # the stored field normals computed from depth are recomputed from


class NormalCodec(Codec):
    def write(self, out, group, sample, fields):
        if sample.get("normal_source") == "depth":
            group.attrs["normal_source"] = "depth"  # exactly recomputable from the stored depth and K
            return
        for field in fields:
            out.map(group, field.name, quantise_normal(sample[field.name]))

    def read(self, sample_read, fields):
        if sample_read.attrs.get("normal_source") == "depth":
            camera = Camera(sample_read.attrs["K"], sample_read.attrs["hw"])
            normal = _normals_from_stored_depth(*sample_read.grown(DEPTH_SOURCE, NORMAL_REACH), sample_read.hw(),
                                                camera, sample_read.window)
            return {field.name: normal for field in fields}
        out = {}
        for field in fields:
            normal = crop(sample_read.group[field.name], sample_read.window).astype(np.float32)
            norm = np.sqrt((normal * normal).sum(-1))
            valid = sample_read.field(field.valid) if field.valid else norm > 0
            normal *= np.where(valid & (norm > 0), 1.0 / np.maximum(norm, 1e-12), 0.0)[..., None]
            out[field.name] = normal
        return out

    def required(self, group, fields):
        return () if group.attrs.get("normal_source") == "depth" else super().required(group, fields)


def _normals_from_stored_depth(grown: np.ndarray, origin: tuple[int, int], hw: tuple[int, int], camera: Camera,
                               window) -> np.ndarray:
    """Normals computed from depth at write time are recomputed, bit for bit, from the stored depth of the
    window grown by the kernel's 1-pixel reach (clipped to the image, whose border pixels are invalid).
    grown: that depth, whose top-left pixel is `origin` (ya, xa); hw: the window's (h, w)."""
    ya, xa = origin
    y0, x0 = (window[0], window[1]) if window is not None else (0, 0)
    normal, _ = normals_from_depth(grown[None], camera.cropped(xa, ya, grown.shape).K[None])
    return normal[0, y0 - ya:y0 - ya + hw[0], x0 - xa:x0 - xa + hw[1]]  # a view: no copy


CLASS_BITS = "0:3"   # flags[0:3]: the one class map of a flags byte


def flag_bits(fields) -> list[int | None]:
    """Each flags field's place, from its storage name: None for the class map (flags[0:3]), the bit B of a
    mask (flags[B], 3 <= B <= 7); ValueError otherwise or when two fields claim the same place."""
    places: list[int | None] = []
    for field in fields:
        _, bits = storage_parts(field.storage)
        if bits == CLASS_BITS:
            place = None
        elif bits is not None and bits.isdigit() and 3 <= int(bits) <= 7:
            place = int(bits)
        else:
            raise ValueError(f"field {field.name!r}: storage {field.storage!r} is not flags[0:3] (the class map) "
                             f"or flags[B] (a mask at bit B, 3 <= B <= 7)")
        if place in places:
            raise ValueError(f"field {field.name!r}: its place in the flags byte, {field.storage!r}, is taken")
        places.append(place)
    return places


class FlagsCodec(Codec):
    """Small fields in one byte per pixel, each at the bits its storage name gives: each HDF5 dataset costs a
    compression pass."""

    def write(self, out, group, sample, fields):
        places = flag_bits(fields)
        classes = next((sample[f.name] for f, place in zip(fields, places) if place is None), None)
        masks = {place: sample[f.name] for f, place in zip(fields, places) if place is not None}
        shape = np.shape(sample[fields[0].name])
        out.map(group, FLAGS_DATASET, pack_flags(classes, masks, shape))

    def read(self, sample_read, fields):
        flags = crop(sample_read.group[FLAGS_DATASET], sample_read.window)
        return {f.name: unpack_classes(flags) if place is None else unpack_mask(flags, place)
                for f, place in zip(fields, flag_bits(fields))}

    def required(self, group, fields):
        return (FLAGS_DATASET,)


class UnitUint8Codec(Codec):
    def write(self, out, group, sample, fields):
        for field in fields:
            out.map(group, field.name, quantise_unit(sample[field.name]))

    def read(self, sample_read, fields):
        return {field.name: np.divide(crop(sample_read.group[field.name], sample_read.window),
                                      np.float32(UNIT_SCALE), dtype=np.float32) for field in fields}


class Float32Codec(Codec):
    def write(self, out, group, sample, fields):
        for field in fields:
            out.map(group, field.name, np.asarray(sample[field.name], np.float32))

    def read(self, sample_read, fields):
        return {field.name: crop(sample_read.group[field.name], sample_read.window) for field in fields}


class MaskCodec(Codec):
    def write(self, out, group, sample, fields):
        for field in fields:
            out.map(group, field.name, np.asarray(sample[field.name], bool).view(np.uint8))

    def read(self, sample_read, fields):
        return {field.name: crop(sample_read.group[field.name], sample_read.window).astype(bool) for field in fields}


def _point_dims(field) -> tuple[int, ...]:
    """The trailing dims of an "N x ..." points field: "N x 2" -> (2,), "N" -> ()."""
    return tuple(int(part) for part in field.shape.split("x")[1:])


class PointsCodec(Codec):
    """One point set (keypoints (N, 2) xy and keypoint_scores (N,)): all its fields or none."""

    def write(self, out, group, sample, fields):
        if sample.get(fields[0].name) is None:
            return
        for field in fields:
            out.array(group, field.name, np.asarray(sample[field.name], np.float32).reshape(-1, *_point_dims(field)))

    def read(self, sample_read, fields):
        group = sample_read.group
        if fields[0].name not in group:
            return {}
        out = {field.name: group[field.name][...] for field in fields}
        if sample_read.window is not None:
            xy = next(field.name for field in fields if _point_dims(field) == (2,))
            inside = points_inside(out[xy], sample_read.window)
            out = {name: points[inside] for name, points in out.items()}
            out[xy] -= _window_origin(sample_read.window)
        return out

    def required(self, group, fields):
        return ()


# storage names are keyed by their codec part (storage_parts); this is also the order the writer stores them in
CODECS: dict[str, Codec] = {
    "attr": AttrCodec(), "jpeg_tiles": JpegTilesCodec(), "depth": DepthCodec(), "flags": FlagsCodec(),
    "normal": NormalCodec(), "unit_uint8": UnitUint8Codec(), "float32": Float32Codec(), "mask": MaskCodec(),
    "points": PointsCodec(),
}


def stored_groups(fields) -> list[tuple[Codec, tuple]]:
    """(codec, its Field entries) for every stored field of `fields`, in CODECS order."""
    by_codec: dict[str, list] = {}
    for field in fields:
        if field.storage != "derived":
            name, _ = storage_parts(field.storage)
            if name not in CODECS:
                raise ValueError(f"field {field.name!r}: unknown storage {field.storage!r}; one of {list(CODECS)}")
            by_codec.setdefault(name, []).append(field)
    return [(CODECS[name], tuple(by_codec[name])) for name in CODECS if name in by_codec]


def map_chunks(array: np.ndarray) -> tuple[int, ...]:
    return (min(MAP_CHUNK, array.shape[0]), min(MAP_CHUNK, array.shape[1])) + array.shape[2:]

