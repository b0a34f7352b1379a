import numpy as np
import pytest

from labelgen.teachers.cache import TeacherCache, image_digest


def entry():
    return {"normals": np.linspace(-1, 1, 48, dtype=np.float16).reshape(4, 4, 3),
            "segment_names": np.array(["sky", "road"]), "segment_ids": np.array([1, 2], np.int32)}


def test_an_entry_reads_back_as_written_and_leaves_no_temp_file(tmp_path):
    cache = TeacherCache(tmp_path)
    assert cache.get("teacher", "ab" * 32) == (None, "miss")
    cache.put("teacher", "ab" * 32, entry())
    arrays, status = cache.get("teacher", "ab" * 32)
    assert status == "hit" and sorted(arrays) == sorted(entry())
    for name, value in entry().items():
        np.testing.assert_array_equal(arrays[name], value)
        assert arrays[name].dtype == value.dtype
    assert [p.name for p in (tmp_path / "teacher" / "ab").iterdir()] == ["ab" * 32 + ".npz"]
    assert cache.get("another teacher", "ab" * 32) == (None, "miss")


@pytest.mark.parametrize("damage", ["truncate", "garbage", "flip", "checksum"])
def test_a_damaged_entry_is_reported_damaged_and_a_put_replaces_it(tmp_path, damage):
    cache = TeacherCache(tmp_path)
    cache.put("t", "cd" * 32, entry())
    path = cache.path("t", "cd" * 32)
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"\0" * 100)
    elif damage == "flip":   # inside a member's stored bytes: zlib or the checksum catches it
        data[len(data) // 3] ^= 0xFF
        path.write_bytes(bytes(data))
    else:                    # well-formed npz whose arrays do not match their checksum
        other = entry()
        other["segment_ids"] = np.array([1, 3], np.int32)
        np.savez(path, **other, _sha256=np.array("0" * 64))
    assert cache.get("t", "cd" * 32) == (None, "damaged")
    cache.put("t", "cd" * 32, entry())
    assert cache.get("t", "cd" * 32)[1] == "hit"


def test_the_image_digest_follows_content_and_shape_only():
    image = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    assert image_digest(image) == image_digest(image.copy())
    assert image_digest(image) != image_digest(image.reshape(3, 2, 3))
    changed = image.copy()
    changed[0, 0, 0] += 1
    assert image_digest(image) != image_digest(changed)
    assert image_digest(np.asfortranarray(image)) == image_digest(image)
