import threading

import cv2
import h5py
import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.io.arrays import read_array
from labelgen.io.depth import depth_size, read_depth
from labelgen.io.exr import exr_size, read_exr, write_exr
from labelgen.io.images import decode_image, image_size, read_image
from labelgen.io.policy import InputPolicy, active_policy, applied, check_pixels, input_file

from ..faultdata import bomb_png, exr_header_only, fifo, npy_header_only
from .conftest import write_jpg


def kind_of(call) -> str:
    with pytest.raises(InputError) as err:
        call()
    return err.value.kind


def test_input_file_refuses_what_is_not_a_regular_file(tmp_path):
    write_jpg(tmp_path / "a.jpg")
    assert input_file(tmp_path / "a.jpg", what="image", missing_kind="missing_image") == tmp_path / "a.jpg"
    fifo(tmp_path / "pipe.jpg")
    (tmp_path / "folder.jpg").mkdir()
    assert kind_of(lambda: input_file(tmp_path / "pipe.jpg", what="image", missing_kind="m")) == "not_a_file"
    assert kind_of(lambda: input_file(tmp_path / "folder.jpg", what="image", missing_kind="m")) == "not_a_file"
    assert kind_of(lambda: input_file(tmp_path / "gone.jpg", what="image", missing_kind="m")) == "m"
    assert input_file(tmp_path / "folder.jpg", what="folder", missing_kind="m", folder=True).is_dir()
    # the readers refuse a FIFO at once instead of blocking on it
    assert kind_of(lambda: read_image(tmp_path / "pipe.jpg")) == "not_a_file"
    assert kind_of(lambda: image_size(tmp_path / "pipe.jpg")) == "not_a_file"


def test_paths_are_confined_to_the_data_root(tmp_path):
    root, outside = tmp_path / "root", tmp_path / "outside"
    write_jpg(outside / "x.jpg")
    write_jpg(root / "images" / "in.jpg")
    (root / "images" / "link.jpg").symlink_to(outside / "x.jpg")
    (root / "inner").symlink_to(root / "images")  # a link that stays inside is fine
    with applied(InputPolicy(), root):
        assert read_image(root / "images" / "in.jpg").shape == (16, 24, 3)
        assert read_image(root / "inner" / "in.jpg").shape == (16, 24, 3)
        for escaping in (root / "images" / "link.jpg", root / ".." / "outside" / "x.jpg", outside / "x.jpg"):
            with pytest.raises(InputError) as err:
                read_image(escaping)
            assert err.value.kind == "outside_root" and "allow_outside_root" in err.value.hint
    with applied(InputPolicy(allow_outside_root=True), root):
        assert read_image(root / "images" / "link.jpg").shape == (16, 24, 3)
    assert read_image(outside / "x.jpg").shape == (16, 24, 3)  # no data root in force: not confined


def test_pixel_limit_is_read_from_headers_before_decoding(tmp_path):
    bomb = bomb_png(tmp_path / "bomb.png", (10000, 10000))
    assert bomb.stat().st_size < 20_000 and image_size(bomb) == (10000, 10000)
    with pytest.raises(InputError) as err:
        read_image(bomb)
    assert err.value.kind == "too_many_pixels" and "100.0 MP" in err.value.message
    for shape, path in (((30000, 30000), tmp_path / "d.npy"), ((1, 1, 30000, 30000), tmp_path / "e.npz")):
        npy_header_only(path, shape)
        assert kind_of(lambda p=path: read_array(p, names=("depth",), what="depth")) == "too_many_pixels"
    exr = exr_header_only(tmp_path / "d.exr", (20000, 30000))
    assert exr_size(exr) == (20000, 30000) and kind_of(lambda: read_exr(exr)) == "too_many_pixels"
    with h5py.File(tmp_path / "d.h5", "w") as handle:
        handle.create_dataset("depth", shape=(30000, 30000), dtype=np.float32, chunks=(256, 256))
    assert depth_size(tmp_path / "d.h5", "h5") == (30000, 30000)
    assert kind_of(lambda: read_depth(tmp_path / "d.h5", "h5")) == "too_many_pixels"
    assert kind_of(lambda: read_depth(bomb, "png16")) == "too_many_pixels"


def test_pixel_limit_is_configurable_and_per_thread(tmp_path):
    write_jpg(tmp_path / "a.jpg", hw=(16, 24))
    with applied(InputPolicy(max_pixels=16 * 24)):
        assert read_image(tmp_path / "a.jpg").shape == (16, 24, 3)
    seen = []
    with applied(InputPolicy(max_pixels=100)):
        assert kind_of(lambda: read_image(tmp_path / "a.jpg")) == "too_many_pixels"
        thread = threading.Thread(target=lambda: seen.append(active_policy().max_pixels))
        thread.start()
        thread.join()
    assert seen == [InputPolicy().max_pixels]  # a policy applies to the thread that applied it
    check_pixels((8000, 8000), path="x", what="image")  # the default: 64 MP


def test_exr_size_matches_the_writer(tmp_path):
    write_exr(tmp_path / "d.exr", np.ones((17, 29), np.float32))
    assert exr_size(tmp_path / "d.exr") == (17, 29)
    (tmp_path / "bad.exr").write_bytes(b"\x76\x2f\x31\x01\x02\x00\x00\x00garbage")
    assert kind_of(lambda: exr_size(tmp_path / "bad.exr")) == "unreadable_depth"


def test_decode_image_checks_other_formats_through_their_header(tmp_path, capfd):
    cv2.imwrite(str(tmp_path / "a.bmp"), np.zeros((12, 20, 3), np.uint8))
    flags = cv2.IMREAD_COLOR
    assert decode_image(tmp_path / "a.bmp", flags, what="image", missing_kind="m", unreadable_kind="u").shape == \
        (12, 20, 3)
    with applied(InputPolicy(max_pixels=100)):
        assert kind_of(lambda: decode_image(tmp_path / "a.bmp", flags, what="image", missing_kind="m",
                                            unreadable_kind="u")) == "too_many_pixels"
    (tmp_path / "junk.png").write_bytes(b"not an image")
    assert kind_of(lambda: decode_image(tmp_path / "junk.png", flags, what="image", missing_kind="m",
                                        unreadable_kind="u")) == "u"
    assert "WARN" not in capfd.readouterr().err  # bytes are decoded: OpenCV's imread warnings never print
