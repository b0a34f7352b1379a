from labelgen.cli import main
from labelgen.shards.index import write_dataset
from labelgen.shards.verify import verify_dataset


def test_healthy_dataset_verifies(tmp_path, samples, capsys):
    write_dataset(tmp_path, samples, shard_size=2)
    assert verify_dataset(tmp_path, deep=True) == []
    assert main(["verify", str(tmp_path)]) == 0
    assert "OK" in capsys.readouterr().out


def test_flipped_byte_is_named(tmp_path, samples, capsys):
    index = write_dataset(tmp_path, samples, shard_size=2)
    shard = tmp_path / index["shards"][1]["file"]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0x01
    shard.write_bytes(bytes(data))
    problems = verify_dataset(tmp_path)
    assert len(problems) == 1 and "shard-00001.h5" in problems[0] and "sha256" in problems[0]
    assert main(["verify", str(tmp_path)]) == 1
    assert "shard-00001.h5" in capsys.readouterr().out


def test_missing_shard_is_named(tmp_path, samples):
    index = write_dataset(tmp_path, samples, shard_size=2)
    (tmp_path / index["shards"][2]["file"]).unlink()
    problems = verify_dataset(tmp_path)
    assert problems == [f"{tmp_path / index['shards'][2]['file']}: missing shard"]


def test_pair_index_is_checked(tmp_path, samples):
    write_dataset(tmp_path, samples, pairs=[("0001/img0", "0001/img1", 0.5)])
    (tmp_path / "pairs.npz").write_bytes(b"garbage")
    assert verify_dataset(tmp_path) == [f"{tmp_path / 'pairs.npz'}: sha256 differs from the index's"]


def test_deep_verify_names_the_damaged_sample_of_a_shard_whose_sha256_differs(tmp_path, samples, capsys):
    from .test_integrity import _flip_byte_in_chunk

    index = write_dataset(tmp_path, samples, shard_size=2)
    _flip_byte_in_chunk(tmp_path / index["shards"][1]["file"], "samples/00001/depth")
    problems = verify_dataset(tmp_path, deep=True)
    assert len(problems) == 2 and "sha256" in problems[0]
    assert "sample 0001/img3: corrupt data in 'depth'" in problems[1]
    assert verify_dataset(tmp_path) == problems[:1]
