import pytest

from labelgen.errors import ConfigError
from labelgen.teachers.checkpoints import checkpoint_sha256, key_mismatch, resolve_checkpoint


def hub_cache(root, repo: str, files: dict) -> None:
    """A Hugging Face hub cache holding `files` of `repo` at its main revision (huggingface_hub's layout)."""
    folder = root / f"models--{repo.replace('/', '--')}"
    (folder / "refs").mkdir(parents=True)
    (folder / "refs" / "main").write_text("0" * 40)
    snapshot = folder / "snapshots" / ("0" * 40)
    snapshot.mkdir(parents=True)
    for name, data in files.items():
        (snapshot / name).write_bytes(data)


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    from huggingface_hub import constants

    root = tmp_path / "hub"
    root.mkdir()
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(root))
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    return root


def test_a_local_path_is_taken_as_it_is(tmp_path):
    path = tmp_path / "model.pt"
    path.write_bytes(b"weights")
    assert resolve_checkpoint(str(path), role="normals", filename="model.pt", allow_download=False) == path
    assert resolve_checkpoint(None, role="normals", filename="model.pt", allow_download=False) is None


def test_a_hub_id_resolves_from_the_local_cache_only(cache_dir):
    hub_cache(cache_dir, "someone/moge-tiny", {"model.pt": b"weights"})
    path = resolve_checkpoint("someone/moge-tiny", role="normals", filename="model.pt", allow_download=False)
    assert path.read_bytes() == b"weights"
    folder = resolve_checkpoint("someone/moge-tiny", role="segmentation", filename=None, allow_download=False)
    assert (folder / "model.pt").read_bytes() == b"weights"


def test_a_hub_id_not_in_the_cache_is_an_error_naming_it_and_nothing_is_downloaded(cache_dir, monkeypatch):
    import huggingface_hub

    asked = []
    real = huggingface_hub.hf_hub_download
    monkeypatch.setattr(huggingface_hub, "hf_hub_download",
                        lambda *a, **k: asked.append(k["local_files_only"]) or real(*a, **k))
    with pytest.raises(ConfigError, match="'someone/absent' is not in the local Hugging Face cache") as err:
        resolve_checkpoint("someone/absent", role="normals", filename="model.pt", allow_download=False)
    assert err.value.kind == "checkpoint_not_cached" and "allow_download" in err.value.hint
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # wins over allow_download
    with pytest.raises(ConfigError, match="not in the local"):
        resolve_checkpoint("someone/absent", role="normals", filename="model.pt", allow_download=True)
    assert asked == [True, True]


@pytest.mark.parametrize("given", ["./missing.pt", "/nowhere/model.pt", "not-a-hub-id", "a/b/c"])
def test_a_path_that_does_not_exist_is_an_error(given):
    with pytest.raises(ConfigError, match="no such file or folder"):
        resolve_checkpoint(given, role="normals", filename="model.pt", allow_download=False)


def test_the_sha256_of_a_folder_follows_names_and_contents(tmp_path):
    folder = tmp_path / "ckpt"
    folder.mkdir()
    (folder / "config.json").write_text("{}")
    (folder / "model.safetensors").write_bytes(b"abc")
    first = checkpoint_sha256(folder)
    assert first == checkpoint_sha256(folder) and len(first) == 64
    (folder / "model.safetensors").write_bytes(b"abd")
    assert checkpoint_sha256(folder) != first
    assert checkpoint_sha256(folder / "config.json") != checkpoint_sha256(folder)
    assert checkpoint_sha256(None) is None


def test_key_mismatch_names_the_keys_and_passes_a_clean_load():
    key_mismatch([], [], path="x", what="MoGe-2")
    with pytest.raises(ConfigError, match=r"9 missing key\(s\): k0, k1, k2, k3, k4, k5, \.\.\.; 1 unexpected"):
        key_mismatch([f"k{i}" for i in range(9)], ["extra"], path="x", what="MoGe-2")
