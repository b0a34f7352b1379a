import cv2
import numpy as np
import pytest

from labelgen.errors import InputError, SetupError
from labelgen.io.depth import depth_size, read_depth, sanitize_depth
from labelgen.io.exr import write_exr

from ..faultdata import UNREGISTERED_H5_FILTER, h5_with_missing_filter
from .conftest import write_colmap_array, write_h5

DEPTH = np.arange(1, 16 * 24 + 1, dtype=np.float32).reshape(16, 24) / 10


def test_h5_round_trip_and_metadata_shape(tmp_path):
    write_h5(tmp_path / "d.h5", DEPTH)
    np.testing.assert_array_equal(read_depth(tmp_path / "d.h5", "h5"), DEPTH)
    assert depth_size(tmp_path / "d.h5", "h5") == (16, 24)


def test_truncated_h5(tmp_path):
    write_h5(tmp_path / "d.h5", np.random.default_rng(0).random((64, 64)))
    data = (tmp_path / "d.h5").read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    for call in (lambda: read_depth(tmp_path / "cut.h5", "h5"), lambda: depth_size(tmp_path / "cut.h5", "h5")):
        with pytest.raises(InputError) as err:
            call()
        assert err.value.kind == "truncated_h5" and "cut.h5" in str(err.value)


def test_h5_compressed_with_a_filter_this_installation_lacks_is_a_setup_error(tmp_path):
    import h5py

    path = h5_with_missing_filter(tmp_path / "d.h5", np.full((16, 24), 2.0, np.float32))
    with h5py.File(path) as handle:
        assert str(UNREGISTERED_H5_FILTER) in handle["depth"]._filters   # the patch took
    assert depth_size(path, "h5") == (16, 24)   # the header needs no filter
    with pytest.raises(SetupError) as err:
        read_depth(path, "h5")
    assert err.value.kind == "missing_codec" and err.value.path == str(path)
    assert f"filter {UNREGISTERED_H5_FILTER}" in err.value.message and "hdf5plugin" in err.value.hint


def test_h5_without_depth_dataset_and_garbage(tmp_path):
    write_h5(tmp_path / "d.h5", DEPTH, dataset="z")
    with pytest.raises(InputError) as err:
        read_depth(tmp_path / "d.h5", "h5")
    assert err.value.kind == "unreadable_depth" and "'z'" in str(err.value)
    (tmp_path / "g.h5").write_bytes(b"garbage" * 10)
    with pytest.raises(InputError) as err:
        read_depth(tmp_path / "g.h5", "h5")
    assert err.value.kind == "unreadable_depth"


def test_missing_depth(tmp_path):
    for fmt, name in [("h5", "x.h5"), ("npy", "x.npy"), ("png16", "x.png"), ("exr", "x.exr"), ("moge", "m")]:
        with pytest.raises(InputError) as err:
            read_depth(tmp_path / name, fmt)
        assert err.value.kind == "missing_depth", fmt


def test_array_formats_round_trip(tmp_path):
    np.save(tmp_path / "d.npy", DEPTH)
    np.savez(tmp_path / "d.npz", depth=DEPTH, other=np.zeros(3))
    np.savez(tmp_path / "only.npz", anything=DEPTH[..., None])
    for name, fmt in [("d.npy", "npy"), ("d.npz", "npz"), ("only.npz", "npz")]:
        np.testing.assert_array_equal(read_depth(tmp_path / name, fmt), DEPTH)
    assert depth_size(tmp_path / "d.npy", "npy") == (16, 24)
    np.save(tmp_path / "obj.npy", np.array([None, 1], dtype=object))
    with pytest.raises(InputError) as err:
        read_depth(tmp_path / "obj.npy", "npy")
    assert err.value.kind == "unreadable_depth"


def test_png16_millimetres_and_exr(tmp_path):
    cv2.imwrite(str(tmp_path / "d.png"), np.array([[0, 1500], [65535, 2]], np.uint16))
    np.testing.assert_allclose(read_depth(tmp_path / "d.png", "png16"), [[0, 1.5], [65.535, 0.002]], rtol=1e-6)
    assert depth_size(tmp_path / "d.png", "png16") == (2, 2)
    cv2.imwrite(str(tmp_path / "eight.png"), np.zeros((2, 2), np.uint8))
    with pytest.raises(InputError) as err:
        read_depth(tmp_path / "eight.png", "png16")
    assert err.value.kind == "unreadable_depth"
    write_exr(tmp_path / "d.exr", DEPTH)
    np.testing.assert_array_equal(read_depth(tmp_path / "d.exr", "exr"), DEPTH)


def test_non_finite_depth_is_invalid_and_all_invalid_is_an_error():
    depth = np.array([[np.nan, np.inf, -np.inf], [-1.0, 0.0, 2.5]], np.float32)
    np.testing.assert_array_equal(sanitize_depth(depth, path="x"), [[0, 0, 0], [0, 0, 2.5]])
    with pytest.raises(InputError) as err:
        sanitize_depth(np.full((2, 2), np.nan, np.float32), path="x")
    assert err.value.kind == "no_valid_depth"


@pytest.mark.parametrize("shape", [(1, 1, 16, 24), (1, 16, 24), (16, 24, 1)])
def test_singleton_axes_around_a_depth_grid_are_dropped(tmp_path, shape):
    np.save(tmp_path / "d.npy", DEPTH.reshape(shape))
    assert depth_size(tmp_path / "d.npy", "npy") == (16, 24)
    np.testing.assert_array_equal(read_depth(tmp_path / "d.npy", "npy"), DEPTH)


@pytest.mark.parametrize("array, words", [
    (DEPTH.astype(np.complex64), "real numbers"),
    (np.stack([DEPTH, DEPTH]), "H x W"),
])
def test_complex_or_stacked_depth_is_refused_at_index_and_read_time(tmp_path, array, words):
    np.save(tmp_path / "d.npy", array)
    for call in (lambda: depth_size(tmp_path / "d.npy", "npy"), lambda: read_depth(tmp_path / "d.npy", "npy")):
        with pytest.raises(InputError) as err:
            call()
        assert err.value.kind == "bad_shape" and words in err.value.message


@pytest.mark.parametrize("name", ["d.npy", "d.npz"])
def test_empty_array_files_are_unreadable_not_a_crash(tmp_path, name):
    (tmp_path / name).write_bytes(b"")
    fmt = name.rsplit(".", 1)[1]
    for call in (lambda: depth_size(tmp_path / name, fmt), lambda: read_depth(tmp_path / name, fmt)):
        with pytest.raises(InputError) as err:
            call()
        assert err.value.kind == "unreadable_depth"


def test_colmap_map_is_column_major_in_width_height(tmp_path):
    write_colmap_array(tmp_path / "a.jpg.geometric.bin", DEPTH)
    data = (tmp_path / "a.jpg.geometric.bin").read_bytes()
    assert data[:8] == b"24&16&1&"
    np.testing.assert_array_equal(np.frombuffer(data[8:16], "<f4"), DEPTH[0, :2])  # x runs fastest
    assert depth_size(tmp_path / "a.jpg.geometric.bin", "colmap") == (16, 24)
    np.testing.assert_array_equal(read_depth(tmp_path / "a.jpg.geometric.bin", "colmap"), DEPTH)  # not transposed


@pytest.mark.parametrize("content, kind", [
    (b"24&16&1&" + b"\0" * (4 * 24 * 16 - 4), "truncated_depth"),    # shorter than its header says
    (b"24&16&1&" + b"\0" * (4 * 24 * 16 + 4), "unreadable_depth"),   # longer
    (b"100000&10000&1&" + b"\0" * 64, "too_many_pixels"),            # 10^9 pixels claimed: refused before reading
    (b"24&16&3&" + b"\0" * (4 * 24 * 16 * 3), "bad_shape"),          # a normal map
    (b"\x89PNG\r\n\x1a\n" + b"\0" * 64, "unreadable_depth"),         # no header
    (b"24&-16&1&", "unreadable_depth"),
    (b"", "unreadable_depth"),
])
def test_colmap_map_header_is_checked_against_the_file_before_reading(tmp_path, content, kind):
    (tmp_path / "d.bin").write_bytes(content)
    for call in (lambda: depth_size(tmp_path / "d.bin", "colmap"), lambda: read_depth(tmp_path / "d.bin", "colmap")):
        with pytest.raises(InputError) as err:
            call()
        assert err.value.kind == kind and "d.bin" in str(err.value)


def test_colmap_map_nan_and_negative_depth_are_invalid(tmp_path):
    depth = DEPTH.copy()
    depth[0, :3] = [np.nan, -1.0, np.inf]
    write_colmap_array(tmp_path / "d.bin", depth)
    clean = sanitize_depth(read_depth(tmp_path / "d.bin", "colmap"), path=tmp_path / "d.bin")
    np.testing.assert_array_equal(clean[0, :3], 0)
    np.testing.assert_array_equal(clean[1:], DEPTH[1:])
    write_colmap_array(tmp_path / "bad.bin", np.full((4, 6), -2.0))
    with pytest.raises(InputError) as err:
        sanitize_depth(read_depth(tmp_path / "bad.bin", "colmap"), path=tmp_path / "bad.bin")
    assert err.value.kind == "no_valid_depth"


def _read_text_depth(path):
    return np.loadtxt(path, dtype=np.float32, ndmin=2)


def test_a_new_depth_format_is_one_registry_entry(tmp_path, monkeypatch):
    """One DepthFormat entry reaches the manifest check, the folder's detection, the index's size check and
    the reader."""
    import json

    from labelgen.io.depth import DEPTH_FORMATS, DepthFormat
    from labelgen.io.folder import index_folder
    from labelgen.io.manifest import SampleRecord

    from .conftest import K_for, write_jpg

    monkeypatch.setitem(DEPTH_FORMATS, "txt", DepthFormat(_read_text_depth, lambda p: _read_text_depth(p).shape,
                                                          ".txt"))
    write_jpg(tmp_path / "images" / "a.jpg", DEPTH.shape)
    (tmp_path / "depth").mkdir()
    np.savetxt(tmp_path / "depth" / "a.txt", DEPTH)
    (tmp_path / "cameras.json").write_text(json.dumps({"a": {"K": K_for(DEPTH.shape).tolist()}}))
    result = index_folder(tmp_path)
    (record,) = result.records
    assert (record.depth, record.depth_format) == ("depth/a.txt", "txt")
    assert SampleRecord.from_json(record.to_json()) == record
    assert np.allclose(read_depth(tmp_path / record.depth, "txt"), DEPTH)


def test_an_unknown_depth_format_is_a_manifest_error(tmp_path):
    write_h5(tmp_path / "d.h5", DEPTH)
    for call in (read_depth, depth_size):
        with pytest.raises(InputError, match="unknown depth format 'tiff'") as err:
            call(tmp_path / "d.h5", "tiff")
        assert err.value.kind == "bad_manifest" and "colmap" in err.value.message
