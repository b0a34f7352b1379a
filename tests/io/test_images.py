import struct

import cv2
import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.io.images import DECODE_FLAGS, image_size, read_image, read_image_file

from .conftest import write_jpg


def test_jpeg_round_trip_is_rgb_and_header_size_matches(tmp_path):
    rgb = np.zeros((16, 24, 3), np.uint8)
    rgb[..., 0] = 200  # red
    cv2.imwrite(str(tmp_path / "x.jpg"), rgb[..., ::-1])
    image = read_image(tmp_path / "x.jpg")
    assert image.shape == (16, 24, 3) and image.dtype == np.uint8
    assert abs(int(image[..., 0].mean()) - 200) <= 3 and image[..., 2].mean() < 5
    assert image_size(tmp_path / "x.jpg") == (16, 24)


def with_exif_orientation(jpeg: bytes, orientation: int) -> bytes:
    """The JPEG with an APP1 EXIF segment whose only tag is Orientation (0x0112)."""
    tiff = b"II*\x00" + struct.pack("<IH", 8, 1) + struct.pack("<HHIHH", 0x0112, 3, 1, orientation, 0) + b"\0" * 4
    payload = b"Exif\x00\x00" + tiff
    return jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + jpeg[2:]


def test_jpeg_bytes_come_back_and_decode_to_the_same_pixels(tmp_path):
    write_jpg(tmp_path / "x.jpg", (13, 29))
    (tmp_path / "rot.jpg").write_bytes(with_exif_orientation((tmp_path / "x.jpg").read_bytes(), 6))
    for name in ("x.jpg", "rot.jpg"):
        image, data = read_image_file(tmp_path / name)
        assert data == (tmp_path / name).read_bytes()
        assert image.shape == (13, 29, 3)
        np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), DECODE_FLAGS)[..., ::-1], image)
    # the orientation tag is real: a decoder that honours it turns the image
    assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR).shape == (29, 13, 3)
    cv2.imwrite(str(tmp_path / "x.png"), image)
    assert read_image_file(tmp_path / "x.png")[1] is None  # only JPEG bytes are kept


def test_png_header_size(tmp_path):
    cv2.imwrite(str(tmp_path / "x.png"), np.zeros((7, 11), np.uint16))
    assert image_size(tmp_path / "x.png") == (7, 11)


def test_jpeg_header_after_large_app_segment_and_progressive(tmp_path):
    write_jpg(tmp_path / "x.jpg", (13, 29))
    data = (tmp_path / "x.jpg").read_bytes()
    payload = b"Exif\x00\x00" + b"\xff" * 3000  # 0xFF bytes inside a segment must not confuse the parser
    app1 = b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload
    (tmp_path / "exif.jpg").write_bytes(data[:2] + app1 + data[2:])
    assert image_size(tmp_path / "exif.jpg") == (13, 29)
    assert read_image(tmp_path / "exif.jpg").shape == (13, 29, 3)
    cv2.imwrite(str(tmp_path / "p.jpg"), np.zeros((9, 10, 3), np.uint8), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert image_size(tmp_path / "p.jpg") == (9, 10)


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_truncated_image_is_unreadable(tmp_path, suffix):
    rgb = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / f"x{suffix}"), rgb)
    data = (tmp_path / f"x{suffix}").read_bytes()
    (tmp_path / f"cut{suffix}").write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(InputError) as err:
        read_image(tmp_path / f"cut{suffix}")
    assert err.value.kind == "unreadable_image" and "cut" in str(err.value)


def test_missing_and_garbage_images(tmp_path):
    with pytest.raises(InputError) as err:
        read_image(tmp_path / "none.jpg")
    assert err.value.kind == "missing_image"
    with pytest.raises(InputError) as err:
        image_size(tmp_path / "none.jpg")
    assert err.value.kind == "missing_image"
    (tmp_path / "g.jpg").write_bytes(b"not an image at all")
    for reader in (read_image, image_size):
        with pytest.raises(InputError) as err:
            reader(tmp_path / "g.jpg")
        assert err.value.kind == "unreadable_image"
