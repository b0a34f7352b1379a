import shutil
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from labelgen.teachers.cache import CHECKSUM_KEY, TeacherCache, arrays_sha256, image_digest


def stored_bytes(path, member: str) -> int:
    """The offset of the middle of a zip member's stored (compressed) bytes."""
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(member)
    header = Path(path).read_bytes()[info.header_offset:info.header_offset + 30]
    name_length, extra_length = struct.unpack("<HH", header[26:30])
    return info.header_offset + 30 + name_length + extra_length + info.compress_size // 2


def entry():
    return {"normals": np.linspace(-1, 1, 48, dtype=np.float16).reshape(4, 4, 3),
            "segment_names": np.array(["sky", "road"]), "segment_ids": np.array([1, 2], np.int32)}


def test_an_entry_reads_back_as_written_and_leaves_no_temp_file(tmp_path):
    cache = TeacherCache(tmp_path)
    assert cache.get("teacher", "ab" * 32)[:2] == (None, "miss")
    cache.put("teacher", "ab" * 32, entry())
    arrays, status, problem = cache.get("teacher", "ab" * 32)
    assert status == "hit" and problem is None and sorted(arrays) == sorted(entry())
    for name, value in entry().items():
        np.testing.assert_array_equal(arrays[name], value)
        assert arrays[name].dtype == value.dtype
    assert [p.name for p in (tmp_path / "teacher" / "ab").iterdir()] == ["ab" * 32 + ".npz"]
    assert cache.get("another teacher", "ab" * 32)[:2] == (None, "miss")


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
    elif damage == "flip":   # inside the normals' compressed bytes: zlib or the checksum catches it
        data[stored_bytes(path, "normals.npy")] ^= 0xFF
        path.write_bytes(bytes(data))
    else:                    # well-formed npz whose arrays do not match their checksum
        other = entry()
        other["segment_ids"] = np.array([1, 3], np.int32)
        np.savez(path, **other, _sha256=np.array("0" * 64))
    found = cache.get("t", "cd" * 32)
    assert found[:2] == (None, "damaged") and found.problem
    cache.put("t", "cd" * 32, entry())
    assert cache.get("t", "cd" * 32).status == "hit"


@pytest.mark.parametrize("move", ["another image", "another teacher"])
def test_an_entry_copied_to_another_key_is_misfiled_never_read_as_that_key(tmp_path, move):
    cache = TeacherCache(tmp_path)
    cache.put("t", "ab" * 32, entry())
    target = cache.path("t", "cd" * 32) if move == "another image" else cache.path("u", "ab" * 32)
    target.parent.mkdir(parents=True)
    shutil.copy(cache.path("t", "ab" * 32), target)
    found = cache.get("t", "cd" * 32) if move == "another image" else cache.get("u", "ab" * 32)
    assert found.arrays is None and found.status == "misfiled"
    assert f"was written for t/{'ab' * 32}" in found.problem
    assert cache.get("t", "ab" * 32).status == "hit"


def test_an_entry_without_a_key_as_an_older_labelgen_wrote_it_is_misfiled(tmp_path):
    cache = TeacherCache(tmp_path)
    path = cache.path("t", "ab" * 32)
    path.parent.mkdir(parents=True)
    np.savez_compressed(path, **entry(), **{CHECKSUM_KEY: np.array(arrays_sha256(entry()))})
    found = cache.get("t", "ab" * 32)
    assert found.status == "misfiled" and "records no key" in found.problem


def test_random_byte_damage_of_an_entry_is_never_read_and_never_raises(tmp_path):
    """A few hundred random mutations (flipped, overwritten, inserted, deleted bytes; truncations) of one
    entry: each one is a hit with the exact arrays (a byte zip does not read, such as a timestamp) or damaged,
    and get() raises nothing, whatever numpy, zipfile or zlib raise inside."""
    cache = TeacherCache(tmp_path)
    cache.put("t", "ab" * 32, entry())
    path = cache.path("t", "ab" * 32)
    original = path.read_bytes()
    rng = np.random.default_rng(29)
    statuses = set()
    for _ in range(300):
        data = bytearray(original)
        for _ in range(int(rng.integers(1, 4))):
            at = int(rng.integers(len(data)))
            how = rng.integers(5)
            if how == 0:
                data[at] ^= 1 << int(rng.integers(8))
            elif how == 1:
                data[at] = int(rng.integers(256))
            elif how == 2:
                data[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 9)), dtype=np.uint8))
            elif how == 3:
                del data[at:at + int(rng.integers(1, 9))]
            else:
                del data[at:]
        path.write_bytes(bytes(data))
        found = cache.get("t", "ab" * 32)
        statuses.add(found.status)
        if found.status == "hit":
            for name, value in entry().items():
                np.testing.assert_array_equal(found.arrays[name], value)
        else:
            assert found.status == "damaged" and found.arrays is None and found.problem
    assert "damaged" in statuses


def test_the_image_digest_follows_content_and_shape_only():
    image = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    assert image_digest(image) == image_digest(image.copy())
    assert image_digest(image) != image_digest(image.reshape(3, 2, 3))
    changed = image.copy()
    changed[0, 0, 0] += 1
    assert image_digest(image) != image_digest(changed)
    assert image_digest(np.asfortranarray(image)) == image_digest(image)


def test_the_redone_entries_are_all_counted_and_the_first_twenty_named_across_shards():
    from labelgen.teachers.stage import MAX_NAMED, TeacherReport

    shards = [TeacherReport(), TeacherReport()]
    for k in range(15):
        shards[0].redone("normals", "damaged", f"/cache/a{k}.npz", "unreadable")
        shards[1].redone("normals", "misfiled", f"/cache/b{k}.npz", "was written for x/y, not x/z")
    run = TeacherReport()
    for shard in shards:
        run.merge(TeacherReport(shard.counts))
    counts = run.counts["normals"]
    assert (counts["damaged"], counts["misfiled"], counts["computed"]) == (15, 15, 0)
    named = counts["entries_redone"]
    assert len(named) == MAX_NAMED == 20 and named[0] == {"path": "/cache/a0.npz", "problem": "damaged: unreadable"}
    assert named[-1]["path"] == "/cache/b4.npz"
