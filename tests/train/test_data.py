import pickle

import numpy as np
import pytest
import torch

import labelgen
from labelgen.errors import ConfigError, SchemaError, ShapeError
from labelgen.fields import STABILITY_VALID
from labelgen.train import ShardDataset, make_loader
from labelgen.train.data import crop_resize, hflip, view_from_sample, view_to_tensors
from labelgen.train.data.source import InMemoryDataset
from labelgen.train.data.views import image_tensor

H, W = 24, 32
K = np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]])


def make_sample(name="s/0", keypoints=True, seed=0):
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=(H, W, 3)).astype(np.float32)
    normal[..., 2] = -np.abs(normal[..., 2]) - 0.5
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    semantic = rng.integers(0, 4, (H, W)).astype(np.uint8)
    weight = np.array([0.1, 1.0, 0.1, 0.5], np.float32)[semantic]
    sample = {
        "name": name, "image": rng.integers(0, 256, (H, W, 3)).astype(np.uint8),
        "depth": rng.uniform(1, 5, (H, W)).astype(np.float32), "K": K.copy(), "pose": np.eye(4),
        "normal": normal, "normal_valid": np.ones((H, W), bool), "semantic": semantic, "semantic_weight": weight,
        "stability": rng.uniform(0.2, 1, (H, W)).astype(np.float32), STABILITY_VALID: np.ones((H, W), bool),
        "sn_vector": normal * weight[..., None], "sn_valid": np.ones((H, W), bool),
    }
    if keypoints:
        sample["keypoints"] = np.array([[3, 4], [20, 10], [31, 23]], np.float32)
        sample["keypoint_scores"] = np.ones(3, np.float32)
    return sample




def test_item_follows_the_view_contract():
    item = ShardDataset(InMemoryDataset([make_sample()]), crop=(16, 20), flip_prob=0.0)[0]
    shapes = {"image": (3, 16, 20), "depth": (16, 20), "K": (3, 3), "normal": (3, 16, 20), "normal_valid": (16, 20),
              "semantic": (16, 20), "semantic_weight": (16, 20), "stability": (16, 20), STABILITY_VALID: (16, 20),
              "sn_vector": (3, 16, 20), "sn_valid": (16, 20), "keypoint_heatmap": (16, 20), "keypoint_valid": (16, 20)}
    dtypes = {"semantic": torch.int64, "normal_valid": torch.bool, STABILITY_VALID: torch.bool,
              "sn_valid": torch.bool, "keypoint_valid": torch.bool}
    assert set(item) == set(shapes) | {"name"} and item["name"] == "s/0"
    for key, shape in shapes.items():
        assert tuple(item[key].shape) == shape, key
        assert item[key].dtype == dtypes.get(key, torch.float32), key
    assert 0.0 <= item["image"].min() and item["image"].max() <= 1.0


def test_crop_moves_K_keypoints_and_pads_outside_the_image():
    view = view_from_sample(make_sample())
    out = crop_resize(view, -3, 5, 26, 30, (30, 26))  # leaves the image on the left and at the bottom
    np.testing.assert_array_equal(out["K"], [[30, 0, 18.5], [0, 30, 6.5], [0, 0, 1]])
    np.testing.assert_array_equal(out["depth"][0, 3:], view["depth"][5, :23])
    assert not out["inside"][:, :3].any() and not out["inside"][19:].any() and out["inside"][:19, 3:].all()
    assert (out["semantic"][:, :3] == 255).all() and not out["sn_valid"][:, :3].any()
    tensors = view_to_tensors(out)
    assert tensors["keypoint_heatmap"][10 - 5, 20 + 3] == 1
    assert tensors["keypoint_heatmap"].sum() == 1  # (3, 4) and (31, 23) left the crop
    assert torch.equal(tensors["keypoint_valid"], torch.from_numpy(out["inside"]))


@pytest.mark.parametrize("scale", [2.0, 0.5])
def test_resized_crop_K_projects_a_3d_point_onto_its_pixel(scale):
    point = np.array([0.3, 0.1, 2.0])
    u, v = (K @ point)[:2] / point[2]
    assert u == int(u) and v == int(v)  # lands on a pixel centre of the original grid
    sample = make_sample()
    sample["depth"][:] = 1.0
    sample["depth"][int(v), int(u)] = 7.0  # nearest resizing keeps the marked block
    view = view_from_sample(sample)
    x0, y0 = 4, 2
    out = crop_resize(view, x0, y0, 20, 16, (round(16 * scale), round(20 * scale)))
    expected = (out["K"] @ point)[:2] / point[2]
    ys, xs = np.nonzero(out["depth"] == 7.0)
    if scale > 1:
        np.testing.assert_allclose([xs.mean(), ys.mean()], expected, atol=1e-9)
    else:  # a 2x nearest downsample keeps the source pixel whose centre is within 0.5 px
        assert len(xs) <= 1
        np.testing.assert_allclose(expected, ((u - x0 + 0.5) * scale - 0.5, (v - y0 + 0.5) * scale - 0.5))


def test_flip_negates_normal_and_sn_x_and_mirrors_K():
    sample = make_sample()
    item = ShardDataset(InMemoryDataset([sample]), crop=None, flip_prob=1.0)[0]
    normal = torch.from_numpy(sample["normal"][:, ::-1].copy()).permute(2, 0, 1)
    assert torch.allclose(item["normal"][0], -normal[0]) and torch.allclose(item["normal"][1:], normal[1:])
    sn = torch.from_numpy(sample["sn_vector"][:, ::-1].copy()).permute(2, 0, 1)
    assert torch.allclose(item["sn_vector"][0], -sn[0]) and torch.allclose(item["sn_vector"][1:], sn[1:])
    assert item["K"][0, 2] == W - 1 - K[0, 2] and item["K"][0, 0] == K[0, 0]
    assert item["keypoint_heatmap"][10, W - 1 - 20] == 1 and item["keypoint_heatmap"][23, 0] == 1
    # a camera point P seen at u sits at u' = W-1-u after the flip, in the mirrored frame (-X, Y, Z)
    view = view_from_sample(sample)
    flipped = hflip(view)
    point = np.array([0.3, 0.1, 2.0])
    u = (K @ point)[0] / point[2]
    mirrored = flipped["pose"][:3, :3] @ point
    assert np.isclose((flipped["K"] @ mirrored)[0] / mirrored[2], W - 1 - u)


def test_no_stored_keypoints_means_no_keypoint_supervision():
    item = ShardDataset(InMemoryDataset([make_sample(keypoints=False)]), crop=(16, 16))[0]
    assert item["keypoint_heatmap"].sum() == 0 and not item["keypoint_valid"].any()


def test_items_depend_on_seed_epoch_and_index_only():
    data = InMemoryDataset([make_sample(f"s/{i}", seed=i) for i in range(3)])
    a, b = ShardDataset(data, crop=(10, 12), scale_range=(0.7, 1.4)), ShardDataset(data, crop=(10, 12),
                                                                                    scale_range=(0.7, 1.4))
    assert torch.equal(a[1]["image"], b[1]["image"])
    b.set_epoch(1)
    assert not torch.equal(a[1]["image"], b[1]["image"])


def test_two_workers_load_the_same_batches_as_one():
    data = InMemoryDataset([make_sample(f"s/{i}", seed=i) for i in range(6)])
    dataset = ShardDataset(data, crop=(12, 14), scale_range=(0.8, 1.25))
    single = list(make_loader(dataset, batch_size=2, num_workers=0, seed=5))
    multi = list(make_loader(dataset, batch_size=2, num_workers=2, seed=5))
    assert [b["name"] for b in single] == [b["name"] for b in multi]
    for x, y in zip(single, multi):
        for key in x:
            if key != "name":
                assert torch.equal(x[key], y[key]), key


def test_a_path_opens_lazily_per_process_and_pickles_without_the_dataset(monkeypatch, tmp_path):
    opened = []

    def fake_open(path):
        opened.append(path)
        return InMemoryDataset([make_sample()])

    monkeypatch.setattr(labelgen, "open_dataset", fake_open, raising=False)
    dataset = ShardDataset(tmp_path, crop=(8, 8))
    assert len(dataset) == 1 and len(opened) == 1
    assert dataset._source._dataset is None  # released before any worker forks
    clone = pickle.loads(pickle.dumps(dataset))
    assert clone[0]["name"] == "s/0" and len(opened) == 2


def test_bad_settings_and_inputs_raise_typed_errors():
    data = InMemoryDataset([make_sample()])
    with pytest.raises(ConfigError):
        ShardDataset(data, crop=(1, 5))
    with pytest.raises(ConfigError):
        ShardDataset(data, flip_prob=2.0)
    with pytest.raises(ConfigError):
        ShardDataset(data, scale_range=(2.0, 1.0))
    broken = make_sample()
    del broken["stability"]
    with pytest.raises(SchemaError, match="stability"):
        ShardDataset(InMemoryDataset([broken]))[0]
    odd = InMemoryDataset([make_sample(), {**make_sample(), "image": np.zeros((H, W + 2, 3), np.uint8),
                                       **{k: np.zeros((H, W + 2) + v.shape[2:], v.dtype) for k, v in
                                          make_sample().items() if isinstance(v, np.ndarray) and v.shape[:2] == (H, W)}}])
    with pytest.raises(ShapeError, match="crop"):
        next(iter(make_loader(ShardDataset(odd, crop=None), batch_size=2, shuffle=False)))


def test_image_tensor_is_channels_first_divided_by_255():
    image = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    tensor = image_tensor(image[:, ::-1])  # a flipped view: not contiguous
    expected = torch.from_numpy(np.ascontiguousarray(image[:, ::-1].transpose(2, 0, 1), np.float32)) / 255.0
    assert tensor.dtype == torch.float32 and tensor.shape == (3, 5, 7) and tensor.is_contiguous()
    assert torch.equal(tensor, expected)
