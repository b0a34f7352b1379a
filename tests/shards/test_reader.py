import multiprocessing as mp

import cv2
import h5py
import numpy as np
import pytest

import labelgen
from labelgen.errors import SchemaError
from labelgen.fields import STABILITY_VALID
from labelgen.io.images import read_image_file
from labelgen.shards.index import write_dataset
from labelgen.shards.schema import SCHEMA_VERSION

from ..io.test_images import with_exif_orientation


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1, 1)))


def test_round_trip_meets_read_contract_tolerances(tmp_path, samples):
    write_dataset(tmp_path, samples, pairs=[("0001/img0", "0001/img1", 0.7), ("0001/img0", "9999/x", 0.5)],
                  shard_size=2)
    ds = labelgen.open_dataset(tmp_path)
    assert len(ds) == 5 and ds.names == [s["name"] for s in samples]
    assert ds.pairs == [("0001/img0", "0001/img1", 0.7)]  # pairs to absent samples are dropped
    for i, src in enumerate(samples):
        got = ds[src["name"]]
        assert got["name"] == src["name"]
        np.testing.assert_array_equal(got["depth"], src["depth"])
        np.testing.assert_array_equal(got["K"], src["K"])
        np.testing.assert_array_equal(got["pose"], src["pose"])
        np.testing.assert_array_equal(got["semantic"], src["semantic"])
        np.testing.assert_allclose(got["semantic_weight"], src["semantic_weight"], atol=1e-6)
        for key in ("normal_valid", STABILITY_VALID, "sn_valid"):
            np.testing.assert_array_equal(got[key], src[key])
        valid = src["normal_valid"]
        assert angle_deg(got["normal"][valid], src["normal"][valid]).max() <= 1.0
        sv = src[STABILITY_VALID]
        assert np.abs(got["stability"][sv] - src["stability"][sv]).max() <= 1 / 255 + 1e-3
        assert np.abs(got["sn_vector"] - src["sn_vector"]).max() <= 2 / 255
        assert got["image"].shape == src["image"].shape and got["image"].dtype == np.uint8
        np.testing.assert_array_equal(got["keypoints"], src["keypoints"])
        assert set(got) >= set(labelgen.LABEL_KEYS)
    assert labelgen.read_sample(tmp_path, 3)["name"] == "0001/img3"


def test_window_read_equals_cropped_full_read(tmp_path, samples):
    write_dataset(tmp_path, samples[:1])
    ds = labelgen.open_dataset(tmp_path)
    full, crop = ds.read(0), ds.read(0, window=(10, 20, 30, 40))
    for key in ("depth", "normal", "semantic", "stability", "sn_vector", "image"):
        np.testing.assert_array_equal(crop[key], full[key][10:40, 20:60])
    assert crop["K"][0, 2] == full["K"][0, 2] - 20 and crop["K"][1, 2] == full["K"][1, 2] - 10
    inside = ((full["keypoints"][:, 0] >= 20) & (full["keypoints"][:, 0] <= 59)
              & (full["keypoints"][:, 1] >= 10) & (full["keypoints"][:, 1] <= 39))
    np.testing.assert_allclose(crop["keypoints"], full["keypoints"][inside] - [20, 10])


def test_unknown_name_and_index_out_of_range(tmp_path, samples):
    write_dataset(tmp_path, samples[:2])
    ds = labelgen.open_dataset(tmp_path)
    with pytest.raises(KeyError, match="nope"):
        ds["nope"]
    with pytest.raises(IndexError):
        ds[7]
    assert ds[np.int64(1)]["name"] == ds[-1]["name"] == ds[1]["name"]
    for slip in (1.0, True, None):   # int() took 1.0 and True as sample 1
        with pytest.raises(TypeError, match="integer index or its name"):
            ds[slip]


def _child_reads(ds, queue):
    queue.put(ds[1]["name"])


def test_dataset_reopens_files_after_fork(tmp_path, samples):
    write_dataset(tmp_path, samples[:2])
    ds = labelgen.open_dataset(tmp_path)
    ds[0]  # parent opens the file first
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_child_reads, args=(ds, queue))
    child.start()
    child.join(30)
    assert queue.get(timeout=5) == "0001/img1"


def test_missing_index_and_truncated_shard_raise_schema_errors(tmp_path, samples):
    with pytest.raises(SchemaError, match="index.json"):
        labelgen.open_dataset(tmp_path)
    index = write_dataset(tmp_path, samples[:2])
    shard = tmp_path / index["shards"][0]["file"]
    shard.write_bytes(shard.read_bytes()[:2000])
    with pytest.raises(SchemaError, match="cannot open shard"):
        labelgen.open_dataset(tmp_path)[0]


def test_shards_are_self_describing(tmp_path, samples):
    index = write_dataset(tmp_path, samples[:1], config={"output": {"long_side": 1024}}, taxonomy_hash="abc")
    with h5py.File(tmp_path / index["shards"][0]["file"]) as handle:
        assert handle.attrs["schema_version"] == SCHEMA_VERSION
        assert "stability" in handle.attrs["contract"] and "eps" in handle.attrs["spec"]
        assert "abc" in handle.attrs["taxonomy_hash"] and "long_side" in handle.attrs["config"]
        assert handle["samples/00000"].attrs["sources"] == '{"image": "/x/0001/img0.jpg"}'


@pytest.mark.parametrize("window", [None, (0, 0, 20, 30), (10, 20, 30, 40), (30, 50, 30, 30)])
def test_normals_from_depth_are_recomputed_exactly(tmp_path, samples, window):
    sample = dict(samples[0], normal_source="depth")
    write_dataset(tmp_path, [sample])
    with h5py.File(next((tmp_path / "shards").glob("*.h5"))) as handle:
        assert "normal" not in handle["samples/00000"]  # not stored
    ds = labelgen.open_dataset(tmp_path)
    got = ds.read(0, window=window)
    y0, x0, h, w = window or (0, 0, 60, 80)
    np.testing.assert_array_equal(got["normal"], sample["normal"][y0:y0 + h, x0:x0 + w])
    np.testing.assert_array_equal(got["normal_valid"], sample["normal_valid"][y0:y0 + h, x0:x0 + w])


def test_coarse_geometry_is_the_full_depth_on_cell_centres(tmp_path, samples):
    write_dataset(tmp_path, samples[:1])
    ds = labelgen.open_dataset(tmp_path)
    full, coarse = ds.read_geometry(0), ds.read_geometry(0, stride=8)
    np.testing.assert_array_equal(coarse["depth"], full["depth"][4::8, 4::8])
    # coarse pixel (1, 2) is full pixel (12, 20): both rays must agree
    ray_full = np.linalg.inv(full["K"]) @ [20.0, 12.0, 1.0]
    ray_coarse = np.linalg.inv(coarse["K"]) @ [2.0, 1.0, 1.0]
    np.testing.assert_allclose(ray_coarse, ray_full)


def test_a_corrupt_or_deeply_nested_index_is_one_schema_error(tmp_path, samples):
    write_dataset(tmp_path, samples[:1])
    (tmp_path / "index.json").write_text("[" * 200_000)
    with pytest.raises(SchemaError, match="nested too deeply"):
        labelgen.open_dataset(tmp_path)
    (tmp_path / "index.json").write_text("[1, 2]")
    with pytest.raises(SchemaError, match="not a JSON object"):
        labelgen.open_dataset(tmp_path)


def test_source_jpeg_bytes_are_stored_as_they_are(tmp_path, samples):
    """The writer stores given JPEG bytes verbatim (EXIF orientation tag included) and says so; the reader
    decodes them to exactly the pixels the run labelled (orientation ignored, like the run's read)."""
    rgb = samples[0]["image"]
    source = tmp_path / "src.jpg"
    source.write_bytes(with_exif_orientation(cv2.imencode(".jpg", rgb[..., ::-1])[1].tobytes(), 6))
    image, jpeg = read_image_file(source)
    passed = {**samples[0], "image": image, "image_jpeg": jpeg}
    write_dataset(tmp_path / "out", [passed, samples[1]])
    ds = labelgen.open_dataset(tmp_path / "out")
    np.testing.assert_array_equal(ds[0]["image"], image)
    with h5py.File(tmp_path / "out" / ds.index["shards"][0]["file"]) as f:
        stored = f["samples/00000"]
        assert stored["image"][...].tobytes() == jpeg and stored.attrs["image_codec"] == "source"
        assert f["samples/00001"].attrs["image_codec"] == "jpeg-q95"
