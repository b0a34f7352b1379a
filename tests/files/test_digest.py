"""file_sha256 reads a file in blocks: the digest of the whole, however many blocks it spans."""
import hashlib

from labelgen.files.digest import content_digest, file_sha256


def test_the_digest_is_that_of_the_whole_file_across_blocks(tmp_path):
    data = bytes(range(256)) * ((1 << 22) // 256 * 2 + 3)   # two 4 MiB blocks and a short one
    (tmp_path / "big").write_bytes(data)
    (tmp_path / "empty").write_bytes(b"")
    assert file_sha256(tmp_path / "big") == hashlib.sha256(data).hexdigest()
    assert file_sha256(str(tmp_path / "empty")) == hashlib.sha256(b"").hexdigest()


def test_content_digest_is_none_for_what_cannot_be_read(tmp_path):
    (tmp_path / "a").write_bytes(b"abc")
    (tmp_path / "folder").mkdir()
    assert content_digest(tmp_path / "a") == file_sha256(tmp_path / "a")
    assert content_digest(tmp_path / "gone") is None and content_digest(tmp_path / "folder") is None
