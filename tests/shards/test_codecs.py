"""Codecs stand alone: parameters in the storage name, no field names bound by hand, any read order."""
import h5py
import numpy as np
import pytest

from labelgen.fields import FIELDS, STABILITY_VALID, Field, register_field, unregister_field
from labelgen.shards.codecs import SampleRead, flag_bits, storage_parts, stored_groups
from labelgen.shards.writer import ShardWriter

from .conftest import labelled_sample


def _stored(tmp_path, sample):
    path = tmp_path / "s.h5"
    with ShardWriter(path, {}) as writer:
        writer.add(sample)
        writer.commit()
    return path


def _reader(handle, window=None, fields=None):
    group = handle["samples/00000"]
    attrs = {"K": group.attrs["K"], "hw": group["depth"].shape, "normal_source": group.attrs.get("normal_source")}
    return SampleRead(group, window, attrs, stored_groups(fields or FIELDS.values()))


@pytest.fixture
def toy_fields():
    """A new mask in the flags byte and a new [0, 1] map: table entries only, no codec edits."""
    register_field(Field("toy_mask", "bool", "H x W", storage="flags[5]"))
    register_field(Field("toy_unit", "float32", "H x W", storage="unit_uint8"))
    yield
    unregister_field("toy_mask")
    unregister_field("toy_unit")


def test_storage_names_carry_their_parameters():
    assert storage_parts("flags[3]") == ("flags", "3") and storage_parts("float32") == ("float32", None)
    flags = [FIELDS[name] for name in ("semantic", "normal_valid", STABILITY_VALID)]
    assert flag_bits(flags) == [None, 3, 4]
    with pytest.raises(ValueError, match="NAME"):
        storage_parts("flags[3")


@pytest.mark.parametrize("storage, problem", [("flags", "is not"), ("flags[x]", "is not"), ("flags[3]", "taken"),
                                              ("flags[8]", "is not"), ("flags[2]", "is not"), ("flags[5:8]", "is not")])
def test_bad_flag_bits_are_refused(storage, problem):
    with pytest.raises(ValueError, match=problem):
        flag_bits([FIELDS["normal_valid"], Field("toy", "bool", "H x W", storage=storage)])


def test_new_fields_round_trip_through_the_table_alone(tmp_path, toy_fields):
    sample = labelled_sample("a", 1)
    rng = np.random.default_rng(3)
    sample["toy_mask"] = rng.random(sample["depth"].shape) > 0.5
    sample["toy_unit"] = rng.random(sample["depth"].shape).astype(np.float32)
    with h5py.File(_stored(tmp_path, sample)) as handle:
        out = _reader(handle).all()
    np.testing.assert_array_equal(out["toy_mask"], sample["toy_mask"])
    assert np.abs(out["toy_unit"] - sample["toy_unit"]).max() <= 0.5 / 255 + 1e-7
    for name in ("semantic", "normal_valid", STABILITY_VALID):  # the other flags keep their bits
        np.testing.assert_array_equal(out[name], sample[name])


@pytest.mark.parametrize("normal_source", [None, "depth"])
def test_any_read_order_gives_the_same_fields(tmp_path, normal_source):
    sample = labelled_sample("a", 2)
    if normal_source:
        sample["normal_source"] = "depth"
    window = (5, 7, 30, 40)
    with h5py.File(_stored(tmp_path, sample)) as handle:
        everything = _reader(handle, window).all()
        alone = _reader(handle, window, [FIELDS["normal"], FIELDS["normal_valid"], FIELDS["depth"]])
        normal = alone.field("normal")  # before its mask or the depth were read
        np.testing.assert_array_equal(alone.field("depth"), everything["depth"])
    np.testing.assert_array_equal(normal, everything["normal"])


def test_a_window_keeps_the_points_inside_it_from_every_array_of_the_set(tmp_path):
    sample = labelled_sample("a", 4)
    sample["keypoints"] = np.array([[1, 1], [20, 10], [50, 40]], np.float32)
    sample["keypoint_scores"] = np.array([0.1, 0.2, 0.3], np.float32)
    with h5py.File(_stored(tmp_path, sample)) as handle:
        out = _reader(handle, (5, 10, 20, 30)).all()
        assert _reader(handle).all()["keypoints"].shape == (3, 2)
    np.testing.assert_array_equal(out["keypoints"], [[10, 5]])
    np.testing.assert_array_equal(out["keypoint_scores"], np.float32([0.2]))
    no_points = {**labelled_sample("b", 5), "keypoints": None}
    with h5py.File(_stored(tmp_path, no_points)) as handle:
        assert "keypoints" not in _reader(handle).all()
