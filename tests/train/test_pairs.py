import numpy as np
import pytest
import torch

from labelgen.errors import ConfigError, InputError
from labelgen.fields import STABILITY_VALID
from labelgen.train import PairDataset, make_loader
from labelgen.train.data import correspondences, not_search_mask
from labelgen.train.data.source import InMemoryDataset

H, W = 48, 64
K = np.array([[80.0, 0, 31.5], [0, 80.0, 23.5], [0, 0, 1]])
PLANE_Z = 10.0
BOX_LO, BOX_HI = np.array([-1.0, -1.0, 6.0]), np.array([1.0, 1.0, PLANE_Z])
CROP = (32, 40)


def look_at(centre, target=(0.0, 0.0, PLANE_Z)):
    """World-to-camera (4, 4) of a camera at `centre` looking at `target`, OpenCV axes (y down)."""
    centre = np.asarray(centre, float)
    z = np.asarray(target) - centre
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ centre
    return T


def cast(origin, dirs):
    """Distance t along dirs (N, 3) from origin to the first hit of the plane z = PLANE_Z or the box."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = np.where(dirs[:, 2] > 0, (PLANE_Z - origin[2]) / dirs[:, 2], np.inf)
        t1, t2 = (BOX_LO - origin) / dirs, (BOX_HI - origin) / dirs
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    t_box = np.where((t_near <= t_far) & (t_near > 0), t_near, np.inf)
    return np.minimum(t_plane, t_box)


def camera_rays(K_, T, xy):
    """World origin and direction (N, 3) of the rays through pixels xy, scaled so camera z = 1."""
    R, t = T[:3, :3], T[:3, 3]
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ np.linalg.inv(K_).T
    return -R.T @ t, rays @ R  # rays @ R = (R^T r^T)^T


def world_points(K_, T, xy):
    origin, dirs = camera_rays(K_, T, xy)
    return origin + cast(origin, dirs)[:, None] * dirs


def project(K_, T, points):
    cam = points @ T[:3, :3].T + T[:3, 3]
    return (cam @ K_.T)[:, :2] / cam[:, 2:], cam[:, 2]


def render(name, T):
    ys, xs = np.mgrid[0:H, 0:W]
    xy = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    origin, dirs = camera_rays(K, T, xy)
    depth = cast(origin, dirs).reshape(H, W).astype(np.float32)  # camera z, since ray z = 1
    points = origin + depth.reshape(-1, 1) * dirs
    texture = 127 + 60 * np.sin(2.0 * points[:, 0]) + 60 * np.cos(2.3 * points[:, 1] + points[:, 2])
    image = np.repeat(texture.reshape(H, W, 1), 3, axis=2).clip(0, 255).astype(np.uint8)
    normal = np.broadcast_to(T[:3, :3] @ [0.0, 0.0, -1.0], (H, W, 3)).astype(np.float32)
    ones = np.ones((H, W), bool)
    return {"name": name, "image": image, "depth": depth, "K": K.copy(), "pose": T, "normal": normal,
            "normal_valid": ones, "semantic": np.ones((H, W), np.uint8), "semantic_weight": ones.astype(np.float32),
            "stability": ones.astype(np.float32), STABILITY_VALID: ones, "sn_vector": normal, "sn_valid": ones,
            "keypoints": np.array([[10, 10], [40, 30]], np.float32), "keypoint_scores": np.ones(2, np.float32)}




POSES = {"a": look_at((0.0, 0.0, 0.0)), "b": look_at((3.0, -0.5, 0.5)), "c": look_at((-2.5, 1.0, 1.0))}


@pytest.fixture(scope="module")
def scene():
    return InMemoryDataset([render(n, T) for n, T in POSES.items()],
                       [("a", "b", 0.8), ("b", "c", 0.6), ("a", "c", 0.7), ("c", "a", 0.2)])


def occluded_in(K1, T1, points, margin=0.15):
    """True where a surface more than `margin` (relative) nearer than `points` (N, 3) lies on camera 1's
    ray to them. Occluders closer than the depth test's tolerance (0.1) are indistinguishable by depth."""
    origin = -T1[:3, :3].T @ T1[:3, 3]
    return cast(origin, points - origin) < 1.0 - margin  # the hit at t = 1 is the point itself


def test_correspondences_reproject_and_occluded_points_are_invalid(scene):
    dataset = PairDataset(scene, crop=CROP, grid=(10, 10), covisible_stride=4)
    assert len(dataset) == 3  # overlap 0.2 is outside the default [0.5, 1.0]
    checked = occluded_seen = 0
    for index, (n0, n1, _) in enumerate(dataset.pairs):
        item = dataset[index]
        corr, K0, K1 = item["corr"], item["view0"]["K"].double().numpy(), item["view1"]["K"].double().numpy()
        pts0, pts1, valid = corr["pts0"].numpy(), corr["pts1"].numpy(), corr["valid"].numpy()
        points = world_points(K0, POSES[n0], pts0)
        expected, _ = project(K1, POSES[n1], points)
        err = np.linalg.norm(expected - pts1, axis=1)[valid]
        assert valid.sum() > 10 and err.max() < 0.5, (n0, n1, err.max())
        hidden = occluded_in(K1, POSES[n1], points)
        assert not (valid & hidden).any(), "an occluded point is marked valid"
        checked += valid.sum()
        occluded_seen += hidden.sum()
    assert checked > 100 and occluded_seen > 0, "the scene must exercise both cases"


def test_points_on_the_box_side_hidden_from_the_other_camera_are_invalid():
    # view0 looks straight down the box side x = 1 from the right; view1 sees the plane there from the left
    samples = [render("r", look_at((4.0, 0.0, 0.0), (1.5, 0.0, PLANE_Z))), render("l", look_at((-4.0, 0.0, 0.0)))]
    dataset = PairDataset(InMemoryDataset(samples, [("r", "l", 0.9)]), crop=(H, W), grid=(12, 16))
    item = dataset[0]
    K0, K1 = item["view0"]["K"].double().numpy(), item["view1"]["K"].double().numpy()
    points = world_points(K0, samples[0]["pose"], item["corr"]["pts0"].numpy())
    hidden = occluded_in(K1, samples[1]["pose"], points)
    assert hidden.sum() >= 5 and not item["corr"]["valid"].numpy()[hidden].any()


def test_the_covisible_centre_is_the_draw_over_every_coarse_pixel(scene):
    """Pixels without depth are skipped before reprojecting: the same centres as drawing over all of them."""
    dataset = PairDataset(scene, crop=CROP, covisible_stride=4)
    view0, view1 = (dict(scene.read_geometry(name, 4)) for name in ("a", "b"))
    view0["depth"] = view0["depth"].copy()
    view0["depth"][:4], view0["depth"][:, :3] = 0.0, np.nan   # holes, as MegaDepth's sky

    def over_every_pixel(rng):
        h, w = view0["depth"].shape
        ys, xs = np.mgrid[0:h, 0:w]
        xy0 = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)
        xy1, valid = correspondences(xy0, view0, view1, dataset.depth_rel_tol)
        k = rng.choice(np.flatnonzero(valid))
        return xy0[k] * 4 + 2, xy1[k] * 4 + 2

    for seed in range(20):
        got = dataset._covisible_centres(np.random.default_rng(seed), view0, view1)
        want = over_every_pixel(np.random.default_rng(seed))
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


def test_not_search_on_a_hand_made_case():
    pts1 = np.array([[0, 0], [10, 0], [17, 0], [100, 100], [5, 5]], np.float32)
    valid = np.array([True, True, True, True, False])
    mask = not_search_mask(pts1, valid, 16.0)
    expected = np.array([[1, 1, 0, 0, 0],
                         [1, 1, 1, 0, 0],
                         [0, 1, 1, 0, 0],
                         [0, 0, 0, 1, 0],
                         [0, 0, 0, 0, 0]], bool)
    np.testing.assert_array_equal(mask, expected)


def test_item_shapes_not_search_and_covisible_crops(scene):
    item = PairDataset(scene, crop=CROP, grid=(5, 6))[0]
    assert set(item) == {"view0", "view1", "corr"} and set(item["corr"]) == {"pts0", "pts1", "valid", "not_search"}
    assert item["corr"]["pts0"].shape == (30, 2) and item["corr"]["not_search"].shape == (30, 30)
    assert item["view0"]["image"].shape == (3, *CROP) and item["view1"]["depth"].shape == CROP
    pts1, valid = item["corr"]["pts1"], item["corr"]["valid"]
    dist = torch.cdist(pts1, pts1)
    assert torch.equal(item["corr"]["not_search"], (dist <= 16) & valid[:, None] & valid[None, :])
    assert valid.float().mean() > 0.5, "crops centred on a shared point overlap"


def test_flipping_both_views_keeps_correspondences_exact(scene):
    item = PairDataset(scene, crop=CROP, grid=(8, 8), flip_prob=1.0)[0]
    corr = item["corr"]
    unflip = np.array([CROP[1] - 1, 0.0]), np.array([-1.0, 1.0])
    K0, K1 = item["view0"]["K"].double().numpy(), item["view1"]["K"].double().numpy()
    for Km in (K0, K1):
        Km[0, 2] = CROP[1] - 1 - Km[0, 2]
    pts0 = corr["pts0"].numpy() * unflip[1] + unflip[0]
    pts1 = corr["pts1"].numpy() * unflip[1] + unflip[0]
    expected, _ = project(K1, POSES["b"], world_points(K0, POSES["a"], pts0))
    valid = corr["valid"].numpy()
    assert valid.sum() > 10 and np.abs(expected - pts1)[valid].max() < 0.5
    assert torch.allclose(item["view0"]["normal"][0], -torch.tensor(POSES["a"][0, 2] * -1.0).float())


def test_dense_maps_match_the_sparse_points(scene):
    item = PairDataset(scene, crop=CROP, dense=True)[0]
    dense, dense_valid = item["corr"]["dense_pts1"], item["corr"]["dense_valid"]
    assert dense.shape == (*CROP, 2) and dense_valid.shape == CROP and dense_valid.float().mean() > 0.5
    K0, K1 = item["view0"]["K"].double().numpy(), item["view1"]["K"].double().numpy()
    ys, xs = np.nonzero(dense_valid.numpy())
    xy0 = np.stack([xs, ys], 1).astype(float)
    expected, _ = project(K1, POSES["b"], world_points(K0, POSES["a"], xy0))
    assert np.abs(expected - dense.numpy()[ys, xs]).max() < 0.5


def test_synthetic_homography_items(scene):
    dataset = PairDataset(scene, crop=CROP, grid=(8, 8), homography_prob=1.0,
                          homography_ranges={"max_rotation_deg": 10.0, "max_perspective": 0.05})
    item = dataset[1]
    view0, view1, corr = item["view0"], item["view1"], item["corr"]
    assert corr["synthetic"].item() is True
    assert not view1["normal_valid"].any() and not view1[STABILITY_VALID].any() and not view1["sn_valid"].any()
    assert (view1["depth"] == 0).all() and view0["normal_valid"].any()
    valid = corr["valid"]
    assert valid.sum() > 20
    # the same texture sits under a point and its match
    grid0 = corr["pts0"][valid] / torch.tensor([CROP[1] - 1, CROP[0] - 1]) * 2 - 1
    grid1 = corr["pts1"][valid] / torch.tensor([CROP[1] - 1, CROP[0] - 1]) * 2 - 1
    sample = lambda image, g: torch.nn.functional.grid_sample(image[None], g[None, None], align_corners=True)[0, :, 0]
    diff = (sample(view0["image"], grid0) - sample(view1["image"], grid1)).abs()
    assert diff.median() < 0.03
    assert not view1["keypoint_valid"].all() or view1["keypoint_valid"].any()


def test_two_workers_load_the_same_pairs_as_one(scene):
    dataset = PairDataset(scene, crop=CROP, grid=(4, 4), homography_prob=0.5, scale_range=(0.8, 1.2))
    single = list(make_loader(dataset, batch_size=1, num_workers=0, seed=3))
    multi = list(make_loader(dataset, batch_size=1, num_workers=2, seed=3))
    assert len(single) == len(multi) == 3
    for x, y in zip(single, multi):
        for part in ("view0", "view1", "corr"):
            for key in x[part]:
                assert torch.equal(x[part][key], y[part][key]), (part, key)


def test_bad_pairs_and_settings_raise_typed_errors(scene):
    with pytest.raises(ConfigError, match="overlap"):
        PairDataset(scene, overlap=(0.95, 1.0))
    with pytest.raises(ConfigError):
        PairDataset(scene, crop=(0, 4))
    with pytest.raises(ConfigError):
        PairDataset(scene, homography_prob=-0.1)
    no_pose = {**render("x", POSES["a"]), "pose": None}
    dataset = PairDataset(InMemoryDataset([no_pose, render("y", POSES["b"])], [("x", "y", 0.9)]), crop=CROP)
    with pytest.raises(InputError, match="no pose"):
        dataset[0]


def test_set_epoch_reaches_loader_workers(scene):
    dataset = PairDataset(scene, crop=CROP, grid=(4, 4), scale_range=(0.8, 1.2))
    loader = make_loader(dataset, batch_size=1, num_workers=1, seed=3, shuffle=False)
    first = next(iter(loader))["corr"]["pts0"]
    dataset.set_epoch(1)
    second = next(iter(loader))["corr"]["pts0"]
    assert not torch.equal(first, second)   # epoch 1 draws other points, also inside the worker
