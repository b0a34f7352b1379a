"""A COLMAP model's files checked before they are trusted: sizes and structure walked before pycolmap reads
them, every reference between the files, and the overlap invariant behind them (issue 29 items 1 and 13)."""
import shutil
import time

import numpy as np
import pytest

from labelgen.errors import InputError, InternalError
from labelgen.io.colmap import Covisibility, covisible_pairs, index_colmap

from .test_colmap import CAMERAS, IMAGES, build_model, write_scene

pycolmap = pytest.importorskip("pycolmap")

FILES = ("rigs", "cameras", "frames", "images", "points3D")


@pytest.fixture
def scene(tmp_path):
    return write_scene(tmp_path / "scene", build_model())


def with_files_of(scene, model, names, tmp_path, *, text=False):
    """Replace the model files `names` of scene/sparse by those `model` writes (another export)."""
    other = tmp_path / "other"
    shutil.rmtree(other, ignore_errors=True)
    other.mkdir()
    (model.write_text if text else model.write)(str(other))
    suffix = "txt" if text else "bin"
    for name in names:
        shutil.copy(other / f"{name}.{suffix}", scene / "sparse" / f"{name}.{suffix}")


def refused(scene) -> InputError:
    with pytest.raises(InputError) as err:
        index_colmap(scene)
    return err.value


def without_point(point_id: int):
    model = build_model()
    model.delete_point3D(point_id)
    return model


@pytest.mark.parametrize("text", [False, True])
def test_points3d_lacking_points_the_images_see_is_refused_naming_both_files(scene, tmp_path, text):
    """A points3D file without point 5 gave 3 pairs with overlaps 1.13-1.16, exit 0."""
    if text:
        shutil.rmtree(scene / "sparse")
        write_scene(scene, build_model(), text=True)
    with_files_of(scene, without_point(5), ["points3D"], tmp_path, text=text)
    err = refused(scene)
    suffix = "txt" if text else "bin"
    assert err.kind == "inconsistent_model" and err.path == str(scene / "sparse")
    assert err.message.startswith(f"images.{suffix} and points3D.{suffix} are out of step: 2D point ")
    assert f"sees 3D point 5, which points3D.{suffix} does not hold" in err.message
    assert "colmap model_converter" in err.hint


def test_each_reference_between_the_files_is_checked(scene, tmp_path):
    original = {path.name: path.read_bytes() for path in (scene / "sparse").iterdir()}

    def restore():
        for name, data in original.items():
            (scene / "sparse" / name).write_bytes(data)

    # tracks naming an image the image file lacks
    fewer = build_model(dict(list(IMAGES.items())[:3]))
    with_files_of(scene, fewer, ["images", "frames"], tmp_path)
    err = refused(scene)
    assert err.message.startswith("points3D.bin and images.bin are out of step: 3D point 1 has 2D point 0 of "
                                  "image 4 in its track, but images.bin holds no image 4")
    restore()
    # an image whose camera the camera file lacks
    cameras = {k: v for k, v in CAMERAS.items() if k != 3}
    with_files_of(scene, build_model({k: v for k, v in IMAGES.items() if v[0] != 3}, cameras), ["cameras"],
                  tmp_path)
    assert refused(scene).message == ("images.bin and cameras.bin are out of step: image 3 (sub/c.jpg) has "
                                      "camera 3, which cameras.bin does not hold")
    restore()
    # 2D points naming other 3D points than the tracks say (same sizes: only the ids differ)
    renamed = {name: (*rest, [{5: 6, 6: 5}.get(p, p) for p in seen]) for name, (*rest, seen) in IMAGES.items()}
    with_files_of(scene, build_model(renamed), ["points3D"], tmp_path)
    err = refused(scene)
    assert "points3D.bin and images.bin are out of step: 3D point 5 has 2D point" in err.message
    assert "but images.bin gives that 2D point 3D point 6" in err.message
    restore()
    # a frame holding an image the image file lacks
    more = build_model({**IMAGES, "e.jpg": (1, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 3.0], [1, 2])})
    with_files_of(scene, more, ["frames"], tmp_path)
    assert refused(scene).message == ("frames.bin and images.bin are out of step: frame 5 holds image 5 of camera "
                                      "1, but images.bin holds no image 5")
    restore()
    (scene / "sparse" / "frames.bin").unlink()
    assert refused(scene).message == "rigs.bin and frames.bin are out of step: frames.bin is missing"
    restore()
    assert len(index_colmap(scene).records) == 3   # the restored model is whole again


def test_the_overlap_invariant_holds_even_on_a_model_that_skipped_the_checks(scene, tmp_path):
    """The reference check stops such a model first; past it, counting another point's row is a labelgen bug,
    raised as one, never an overlap above 1."""
    with_files_of(scene, without_point(5), ["points3D"], tmp_path)
    model = pycolmap.Reconstruction(str(scene / "sparse"))   # pycolmap itself accepts it
    images = [model.images[k] for k in sorted(model.images)]
    with pytest.raises(InternalError, match="sees 3D points the model does not hold") as err:
        covisible_pairs(Covisibility.of(model, images), [im.name for im in images], min_overlap=0.0,
                        max_overlap=1.0, max_scale_ratio=None)
    assert err.value.kind == "internal_error"


def cuts(size: int) -> list[int]:
    return sorted({0, 5, 8, 20, 36, size // 2, size - 1} & set(range(size)))


@pytest.mark.parametrize("name", FILES)
def test_every_cut_or_padded_model_file_is_truncated_model_naming_it(scene, name):
    path = scene / "sparse" / f"{name}.bin"
    original = path.read_bytes()
    for cut in [*cuts(len(original)), None]:
        path.write_bytes(original[:cut] if cut is not None else original + b"\0" * 8)
        err = refused(scene)
        assert (err.kind, err.path) == ("truncated_model", str(path)), (cut, err)
        assert "colmap model_converter" in err.hint
    path.write_bytes(original)


def test_a_36_byte_frames_bin_is_refused_at_once(scene):
    """pycolmap spun 120 s of CPU on it before "Check failed: inserted", naming no file."""
    path = scene / "sparse" / "frames.bin"
    path.write_bytes(path.read_bytes()[:36])
    start = time.perf_counter()
    err = refused(scene)
    assert time.perf_counter() - start < 5
    assert err.kind == "truncated_model" and err.message == "36 bytes, which end inside frame record 1"


def test_a_record_count_no_file_could_hold_is_refused_before_reading_on(scene):
    path = scene / "sparse" / "points3D.bin"
    path.write_bytes(np.uint64(2**62).tobytes() + path.read_bytes()[8:])
    err = refused(scene)
    assert err.kind == "truncated_model" and "too few for the 4611686018427387904 3D point record(s)" in err.message


def test_damaged_fields_found_by_fuzzing_are_one_typed_error(scene):
    """A track length above 2^63 raised OverflowError; an image name that is not UTF-8, UnicodeDecodeError."""
    points = scene / "sparse" / "points3D.bin"
    original = points.read_bytes()
    points.write_bytes(original[:51] + b"\xff" * 8 + original[59:])   # the first point's track length
    assert refused(scene).kind == "truncated_model"
    points.write_bytes(original)
    images = scene / "sparse" / "images.bin"
    data = bytearray(images.read_bytes())
    data[72] = 0x9D   # the first byte of the first image's name (after count, id, pose, camera id)
    images.write_bytes(bytes(data))
    err = refused(scene)
    assert err.kind == "unreadable_model" and "the name of image record 1 is not UTF-8" in err.message
