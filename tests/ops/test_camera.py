import numpy as np

from labelgen.ops.camera import Camera, grid_map, grid_points
from labelgen.ops.resize import resize_sample_arrays


def test_resized_K_pixel_centre_form():
    # spec version 2: cx' = (cx + 0.5) sx - 0.5 (version 1's diag(sx, sy, 1) K gave 400, 300)
    K = np.array([[1000.0, 0, 800], [0, 1000.0, 600], [0, 0, 1]])
    np.testing.assert_allclose(Camera(K, (1200, 1600)).resized((600, 800)).K,
                               [[500, 0, 399.75], [0, 500, 299.75], [0, 0, 1]])


def test_resized_K_follows_cv2_resize():
    # a bright pixel at native (x, y) lands where K' projects the 3D point K put there
    native = np.zeros((40, 60), np.float32)
    native[20:24, 30:36] = 1.0  # a 6x4 block: its centre is (32.5, 21.5), even after INTER_AREA by 1/2
    small = resize_sample_arrays(np.dstack([native] * 3).astype(np.uint8), native, np.eye(3), hw=(20, 30))
    K = np.array([[50.0, 0, 29.5], [0, 50.0, 19.5], [0, 0, 1]])
    point = np.linalg.inv(K) @ [32.5, 21.5, 1.0]
    projected = Camera(K, (40, 60)).resized((20, 30)).K @ point
    ys, xs = np.nonzero(small["depth"])
    np.testing.assert_allclose(projected[:2], [xs.mean(), ys.mean()], atol=1e-9)


def test_points_and_K_move_alike():
    # a pixel carried by grid_points lands where the resized camera projects the 3D point
    K = np.array([[80.0, 0, 31.5], [0, 90.0, 23.0], [0, 0, 1]])
    point = np.array([0.2, -0.1, 1.5])
    pixel = (K @ point)[:2] / point[2]
    resized = Camera(K, (48, 64)).resized((30, 40))
    np.testing.assert_allclose(grid_points(pixel[None], (48, 64), (30, 40))[0], (resized.K @ point)[:2] / point[2])
    np.testing.assert_allclose(grid_map((48, 64), (30, 40)) @ K, resized.K)
    assert resized.hw == (30, 40)


def test_crop_subsample_and_flip():
    K = np.array([[100.0, 0, 50.0], [0, 100.0, 40.0], [0, 0, 1]])
    crop = Camera(K, (80, 100)).cropped(10, 5, (20, 30))
    np.testing.assert_allclose(crop.K[:2, 2], [40.0, 35.0])
    assert crop.hw == (20, 30)
    # stride 8 keeps full pixels 4, 12, ...: full x = 8 x' + 4
    coarse = Camera(K, (80, 100)).subsampled(8)
    assert coarse.hw == (10, 12)
    np.testing.assert_allclose(coarse.K[0], [100.0 / 8, 0, (50.0 - 4) / 8])
    np.testing.assert_allclose(Camera(K, (80, 100)).flipped().K[0, 2], 100 - 1 - 50.0)
    np.testing.assert_array_equal(Camera(K, (80, 100)).flipped().flipped().K, K)
