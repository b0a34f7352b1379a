import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.io.grid import check_aspect
from labelgen.ops.resize import resize_sample_arrays, scale_K, stored_size


def test_stored_size_scales_long_side_and_never_upscales():
    assert stored_size((1200, 1600), 1024) == (768, 1024)
    assert stored_size((1600, 1066), 1024) == (1024, 682)
    assert stored_size((100, 200), 1024) == (100, 200)
    assert stored_size((1200, 1600), None) == (1200, 1600)


def test_scale_K_pixel_centre_form():
    # spec version 2: cx' = (cx + 0.5) sx - 0.5 (version 1's diag(sx, sy, 1) K gave 400, 300)
    K = np.array([[1000.0, 0, 800], [0, 1000.0, 600], [0, 0, 1]])
    np.testing.assert_allclose(scale_K(K, (1200, 1600), (600, 800)),
                               [[500, 0, 399.75], [0, 500, 299.75], [0, 0, 1]])


def test_scale_K_follows_cv2_resize():
    # a bright pixel at native (x, y) lands where K' projects the 3D point K put there
    native = np.zeros((40, 60), np.float32)
    native[20:24, 30:36] = 1.0  # a 6x4 block: its centre is (32.5, 21.5), even after INTER_AREA by 1/2
    small = resize_sample_arrays(np.dstack([native] * 3).astype(np.uint8), native, np.eye(3), hw=(20, 30))
    K = np.array([[50.0, 0, 29.5], [0, 50.0, 19.5], [0, 0, 1]])
    point = np.linalg.inv(K) @ [32.5, 21.5, 1.0]
    projected = scale_K(K, (40, 60), (20, 30)) @ point
    ys, xs = np.nonzero(small["depth"])
    np.testing.assert_allclose(projected[:2], [xs.mean(), ys.mean()], atol=1e-9)


def test_nearest_keeps_values_and_area_image():
    depth = np.zeros((4, 4), np.float32)
    depth[:, 2:] = 7.0
    image = np.zeros((4, 4, 3), np.uint8)
    image[:, 1] = 200
    classes = np.array([[0, 1, 2, 3]] * 4, np.uint8)
    out = resize_sample_arrays(image, depth, np.eye(3), hw=(2, 2), classes=classes)
    assert set(np.unique(out["depth"])) <= {0.0, 7.0}
    np.testing.assert_array_equal(out["classes"], [[1, 3], [1, 3]])  # pixel-centre nearest
    assert out["image"][0, 0, 0] == 100  # area average of 0 and 200
    assert out["classes"].dtype == np.uint8 and set(np.unique(out["classes"])) <= {0, 1, 2, 3}


def test_aspect_check():
    check_aspect((600, 800), (1200, 1600), path="x.png", what="map")
    with pytest.raises(InputError) as err:
        check_aspect((600, 900), (1200, 1600), path="x.png", what="map")
    assert err.value.kind == "aspect_mismatch" and "x.png" in str(err.value)
