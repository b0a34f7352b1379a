"""The image as JPEG tiles: windows decode only the tiles they touch and equal crops of the full image; the
tiles assembled are the image up to JPEG loss; a corrupt tile is an error naming the shard and the sample."""
import json

import cv2
import h5py
import numpy as np
import pytest

import labelgen
from labelgen.errors import SchemaError
from labelgen.shards.index import write_dataset
from labelgen.shards.jpeg_tiles import DECODE_FLAGS, decode_window, encode_tiles, single_tile, tile_boxes
from labelgen.shards.schema import IMAGE_TILE

from .conftest import labelled_sample
from .test_integrity import _flip_byte_in_chunk


def smooth_image(hw, seed=0) -> np.ndarray:
    """A photo-like RGB image: smooth colour gradients plus mild texture (JPEG error stays small)."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:hw[0], 0:hw[1]].astype(np.float32)
    planes = [128 + 90 * np.sin(u / (23 + 7 * c) + c) * np.cos(v / (31 - 5 * c)) for c in range(3)]
    image = np.stack(planes, -1) + rng.normal(0, 4, (*hw, 3))
    return np.clip(image, 0, 255).astype(np.uint8)


def jpeg_round_trip(image: np.ndarray, quality: int = 95) -> np.ndarray:
    """What one JPEG of the whole image (schema 2's layout) decodes to."""
    data = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])[1]
    return cv2.imdecode(data, DECODE_FLAGS)[..., ::-1]


def test_tile_boxes_cover_the_grid_once_with_cut_edge_tiles():
    boxes = tile_boxes((300, 260), 128)
    assert boxes.tolist() == [[0, 0, 128, 128], [0, 128, 128, 128], [0, 256, 128, 4],
                              [128, 0, 128, 128], [128, 128, 128, 128], [128, 256, 128, 4],
                              [256, 0, 44, 128], [256, 128, 44, 128], [256, 256, 44, 4]]
    cover = np.zeros((300, 260), int)
    for y0, x0, h, w in boxes:
        cover[y0:y0 + h, x0:x0 + w] += 1
    assert (cover == 1).all()


def test_tiles_assembled_are_the_image_up_to_jpeg_loss():
    image = smooth_image((300, 420))
    data, table = encode_tiles(image, 128, 95)
    assert table.shape == (3 * 4, 6) and table[-1, 5] == data.size and (table[1:, 4] == table[:-1, 5]).all()
    full = decode_window(data, table, (0, 0, 300, 420))
    assert full.shape == image.shape and full.dtype == np.uint8 and full.flags.c_contiguous
    one_jpeg = jpeg_round_trip(image)   # what one JPEG of the whole image (the layout before tiles) decodes to
    error, one_error = np.abs(full.astype(int) - image), np.abs(one_jpeg.astype(int) - image)
    assert error.mean() <= 1.01 * one_error.mean() and error.max() <= one_error.max() + 2
    difference = np.abs(full.astype(int) - one_jpeg)   # only where chroma upsampling meets a tile edge
    assert difference.mean() < 0.1 and difference.max() <= 8


@pytest.mark.parametrize("window", [(0, 0, 300, 420), (0, 0, 1, 1), (299, 419, 1, 1), (100, 120, 150, 160),
                                    (127, 127, 2, 2), (128, 256, 128, 128), (200, 300, 100, 120)])
def test_a_window_equals_the_crop_of_the_full_image(window):
    image = smooth_image((300, 420), seed=1)
    data, table = encode_tiles(image, 128, 92)
    full = decode_window(data, table, (0, 0, 300, 420))
    y0, x0, h, w = window
    np.testing.assert_array_equal(decode_window(data, table, window), full[y0:y0 + h, x0:x0 + w])


def test_a_window_decodes_only_the_tiles_it_touches():
    image = smooth_image((256, 384))
    data, table = encode_tiles(image, 128, 95)
    data = data.copy()
    start, stop = table[5, 4:]          # the tile at y=128, x=256 (bottom right)
    data[start:stop] = 0                # no longer a JPEG
    top_left = decode_window(data, table, (0, 0, 200, 250))  # touches tiles 0, 1, 3, 4 only
    np.testing.assert_array_equal(top_left, decode_window(*encode_tiles(image, 128, 95), (0, 0, 200, 250)))
    with pytest.raises(OSError, match="y=128, x=256"):
        decode_window(data, table, (100, 200, 100, 100))


def test_a_table_that_leaves_part_of_the_window_uncovered_is_refused():
    image = smooth_image((128, 256))
    data, table = encode_tiles(image, 128, 95)
    with pytest.raises(OSError, match="cover"):
        decode_window(data, table[:1], (0, 0, 128, 256))


def test_one_tile_holds_a_plain_jpeg_as_it_is():
    image = smooth_image((90, 120))
    jpeg = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
    data, table = single_tile(jpeg, (90, 120))
    assert data.tobytes() == jpeg and table.tolist() == [[0, 0, 90, 120, 0, len(jpeg)]]
    np.testing.assert_array_equal(decode_window(data, table, (10, 20, 30, 40)),
                                  cv2.imdecode(np.frombuffer(jpeg, np.uint8), DECODE_FLAGS)[10:40, 20:60, ::-1])


# ------------------------------------------------------------------ in shards
HW = (2 * IMAGE_TILE + 40, 3 * IMAGE_TILE + 8)   # 3 x 4 tiles, cut at the bottom and right


@pytest.fixture
def tiled_samples():
    samples = [labelled_sample(f"0001/img{i}", i, hw=HW) for i in range(2)]
    for k, sample in enumerate(samples):
        sample["image"] = smooth_image(HW, seed=k)
    return samples


def test_a_shard_stores_the_image_as_tiles_and_reads_windows_as_crops(tmp_path, tiled_samples):
    write_dataset(tmp_path, tiled_samples)
    with h5py.File(tmp_path / "shards/shard-00000.h5") as handle:
        group = handle["samples/00000"]
        assert group["image_tiles"].shape == (12, 6) and group["image"].fletcher32 and group["image_tiles"].fletcher32
    ds = labelgen.open_dataset(tmp_path)
    full = ds.read(0)
    assert np.abs(full["image"].astype(int) - jpeg_round_trip(tiled_samples[0]["image"])).mean() < 0.1
    for window in [(0, 0, 1, 1), (90, 100, 200, 250), (HW[0] - 50, HW[1] - 70, 50, 70)]:
        y0, x0, h, w = window
        crop = ds.read(0, window=window)
        for key in ("image", "depth", "normal", "semantic", "stability", "sn_vector"):
            np.testing.assert_array_equal(crop[key], full[key][y0:y0 + h, x0:x0 + w])


@pytest.mark.parametrize("dataset", ["image", "image_tiles"])
def test_a_corrupted_tile_fails_the_read_naming_shard_and_sample(tmp_path, tiled_samples, dataset):
    write_dataset(tmp_path, tiled_samples)
    shard = tmp_path / "shards/shard-00000.h5"
    _flip_byte_in_chunk(shard, f"samples/00001/{dataset}")
    ds = labelgen.open_dataset(tmp_path)
    ds.read(0, window=(0, 0, 50, 50))  # the other sample is intact
    with pytest.raises(SchemaError, match="0001/img1") as err:
        ds.read(1, window=(0, 0, 50, 50))
    assert err.value.kind == "corrupt_shard" and str(shard) in str(err.value.path)


def test_tile_bytes_that_pass_their_checksum_but_do_not_decode_are_named(tmp_path, tiled_samples):
    """Bytes rewritten with a fresh checksum (a writer bug, not a flipped bit): the tile fails to decode."""
    write_dataset(tmp_path, tiled_samples)
    shard = tmp_path / "shards/shard-00000.h5"
    with h5py.File(shard, "r+") as handle:
        group = handle["samples/00001"]
        data = group["image"][...]
        start, stop = group["image_tiles"][0, 4:]
        data[start + 2:stop] = 0
        del group["image"]
        group.create_dataset("image", data=data, chunks=data.shape, fletcher32=True)
    index = json.loads((tmp_path / "index.json").read_text())
    index["shards"][0]["bytes"] = shard.stat().st_size  # as the buggy writer would have recorded it
    (tmp_path / "index.json").write_text(json.dumps(index))
    ds = labelgen.open_dataset(tmp_path)
    np.testing.assert_array_equal(ds.read(1, window=(IMAGE_TILE, 0, 10, 10))["image"].shape, (10, 10, 3))
    with pytest.raises(SchemaError, match="0001/img1.*tile at y=0, x=0") as err:
        ds.read(1, window=(0, 0, 10, 10))
    assert err.value.kind == "corrupt_shard" and str(shard) in str(err.value.path)


def test_source_jpeg_bytes_are_kept_as_one_tile(tmp_path, tiled_samples):
    sample = tiled_samples[0]
    jpeg = cv2.imencode(".jpg", sample["image"][..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 93])[1].tobytes()
    write_dataset(tmp_path, [dict(sample, image_jpeg=jpeg), tiled_samples[1]])
    with h5py.File(tmp_path / "shards/shard-00000.h5") as handle:
        assert handle["samples/00000/image"][...].tobytes() == jpeg
        assert handle["samples/00000/image_tiles"].shape == (1, 6)
        assert handle["samples/00001/image_tiles"].shape == (12, 6)
    ds = labelgen.open_dataset(tmp_path)
    decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), DECODE_FLAGS)[..., ::-1]
    np.testing.assert_array_equal(ds.read(0)["image"], decoded)
    np.testing.assert_array_equal(ds.read(0, window=(5, 6, 70, 80))["image"], decoded[5:75, 6:86])
