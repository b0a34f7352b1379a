import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.io.grid import check_aspect
from labelgen.ops.resize import resize_sample_arrays, stored_size


def test_stored_size_scales_long_side_and_never_upscales():
    assert stored_size((1200, 1600), 1024) == (768, 1024)
    assert stored_size((1600, 1066), 1024) == (1024, 682)
    assert stored_size((100, 200), 1024) == (100, 200)
    assert stored_size((1200, 1600), None) == (1200, 1600)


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
