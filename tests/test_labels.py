import numpy as np
import pytest
import torch

import labelgen
from labelgen import LABEL_KEYS, LabelSpec, ShapeError, compute_labels, compute_labels_batch
from labelgen.fields import STABILITY_VALID

K = np.array([[50.0, 0, 20], [0, 50.0, 15], [0, 0, 1]])


def scene(seed=0):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(2, 3, (30, 40)).astype(np.float32)
    depth[:4] = 0
    classes = rng.choice(np.array([0, 1, 2, 3, 255], np.uint8), (30, 40))
    return depth, classes


def test_keys_dtypes_and_semantic_vector():
    depth, classes = scene()
    out = compute_labels(depth, K, classes=classes)
    assert tuple(out) == LABEL_KEYS
    assert out["semantic"].dtype == np.uint8 and out["normal_valid"].dtype == bool
    np.testing.assert_array_equal(out["semantic"], classes)
    w = np.array([0.1, 1.0, 0.1, 0.5])
    expected_w = np.where(classes == 255, 0.0, w[np.minimum(classes, 3)])
    np.testing.assert_allclose(out["semantic_weight"], expected_w, atol=1e-7)
    sn = out["sn_valid"]
    np.testing.assert_array_equal(sn, out["normal_valid"] & (classes != 255))
    np.testing.assert_allclose(np.linalg.norm(out["sn_vector"][sn], axis=-1), expected_w[sn], atol=1e-6)
    np.testing.assert_allclose(out["sn_vector"][sn] / expected_w[sn][:, None], out["normal"][sn], atol=1e-6)
    assert not out["sn_vector"][~sn].any()
    for key in ("normal", "stability", "sn_vector", "semantic_weight"):
        assert np.isfinite(out[key]).all()


def test_no_classes_means_ignore_everywhere():
    out = compute_labels(scene()[0], K)
    assert (out["semantic"] == 255).all() and not out["sn_valid"].any()


def test_given_normals_are_used():
    depth, classes = scene()
    given = np.zeros((30, 40, 3), np.float32)
    given[..., 0] = -3.0
    out = compute_labels(depth, K, classes=classes, normals=given)
    assert out["normal_valid"].all()
    np.testing.assert_allclose(out["normal"][..., 0], -1.0)


@pytest.mark.parametrize("backend", [None, "torch"])
def test_mask_without_normals_equals_the_normals_mask(backend):
    depth, _ = scene()
    depth[10, 10], depth[20, 5], depth[15, 30] = np.nan, np.inf, -1.0   # invalid in every way, inside
    depth[29, 17] = 0
    keys = ("normal_valid", "stability", STABILITY_VALID)
    lean = compute_labels_batch(depth[None], K[None], keys=keys, backend=backend)
    full = compute_labels_batch(depth[None], K[None], backend=backend)
    assert "normal" not in lean
    for key in keys:
        np.testing.assert_array_equal(lean[key], full[key])
    assert not lean["normal_valid"][0, [0, -1]].any() and not lean["normal_valid"][0, :, [0, -1]].any()
    assert not lean["normal_valid"][0, 9:12, 9:12][[0, 1, 1, 2], [1, 0, 2, 1]].any()  # 4-neighbours of the NaN


def test_batched_equals_per_image(device):
    scenes = [scene(s) for s in range(3)]
    batch = compute_labels_batch(torch.tensor(np.stack([d for d, _ in scenes]), device=device),
                                 torch.tensor(np.stack([K] * 3), device=device),
                                 classes=torch.tensor(np.stack([c for _, c in scenes]), device=device))
    for b, (depth, classes) in enumerate(scenes):
        single = compute_labels(depth, K, classes=classes)
        for key in LABEL_KEYS:
            np.testing.assert_allclose(batch[key][b].cpu().numpy(), single[key], atol=1e-5)


def test_torch_input_and_spec_options():
    depth, _ = scene()
    out = compute_labels(torch.from_numpy(depth), torch.from_numpy(K), spec=LabelSpec(holes="unstable"))
    assert out[STABILITY_VALID].all()


@pytest.mark.parametrize("depth,k,match", [
    (np.ones((4, 5, 6)), K, "depth must be"),
    (np.ones((10, 10)), np.eye(4), "K must be 3x3"),
    (np.ones((10, 10)), np.array([[1.0, 0.5, 1], [0, 1, 1], [0, 0, 1]]), "zero-skew"),
    (np.ones((10, 10)), np.array([[-1.0, 0, 1], [0, 1, 1], [0, 0, 1]]), "fx > 0"),
    (np.array([["a", "b"], ["c", "d"]]), K, "numeric"),
    (np.ones((2, 2)), K, "at least 3x3"),
])
def test_bad_inputs_raise_typed_errors(depth, k, match):
    with pytest.raises(ShapeError, match=match):
        compute_labels(depth, k)


def test_bad_classes_raise():
    depth, classes = scene()
    with pytest.raises(ShapeError, match="outside"):
        compute_labels(depth, K, classes=np.full_like(classes, 7))
    with pytest.raises(ShapeError, match="shape"):
        compute_labels(depth, K, classes=classes[:5])
    with pytest.raises(ShapeError, match="normals"):
        compute_labels(depth, K, normals=np.zeros((30, 40)))


def test_errors_are_labelgen_errors():
    assert issubclass(ShapeError, labelgen.LabelgenError)
