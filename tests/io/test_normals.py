import numpy as np
import pytest

from labelgen.errors import InputError, ShapeError
from labelgen.io.folder import _suffixes
from labelgen.io.normals import NORMAL_FORMATS, NormalFormat, read_normals

UP = np.tile(np.array([0.0, 0.0, -2.0], np.float32), (4, 5, 1))


def test_npy_and_npz_normals_are_made_unit(tmp_path):
    np.save(tmp_path / "n.npy", UP)
    np.savez(tmp_path / "n.npz", normals=UP)
    for name, fmt in (("n.npy", "npy"), ("n.npz", "npz")):
        out = read_normals(tmp_path / name, fmt)
        assert out.dtype == np.float32 and np.allclose(out, [0, 0, -1])


def test_bad_normals_and_unknown_formats_are_typed_errors(tmp_path):
    np.save(tmp_path / "flat.npy", np.zeros((4, 5), np.float32))
    with pytest.raises(ShapeError, match="H x W x 3"):
        read_normals(tmp_path / "flat.npy", "npy")
    with pytest.raises(InputError, match="unknown normals format 'tiff'") as err:
        read_normals(tmp_path / "flat.npy", "tiff")
    assert err.value.kind == "bad_manifest" and all(name in err.value.message for name in NORMAL_FORMATS)


def test_a_folder_finds_normals_by_their_formats_suffixes_in_registry_order(monkeypatch):
    assert _suffixes(NORMAL_FORMATS) == {".npy": "npy", ".npz": "npz", ".png": "png"}
    monkeypatch.setitem(NORMAL_FORMATS, "txt", NormalFormat(np.loadtxt, ".txt"))
    assert list(_suffixes(NORMAL_FORMATS).items())[-1] == (".txt", "txt")
