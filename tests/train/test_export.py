import numpy as np
import pytest
import torch

from labelgen.errors import InputError
from labelgen.train.export import (
    extract,
    extract_batch,
    extract_images,
    list_images,
    load_model,
    nms_top_k,
)


def test_nms_top_k_hand_example():
    heat = torch.zeros(10, 12)
    heat[2, 3], heat[2, 4] = 0.9, 0.5  # 0.5 is suppressed by its neighbour
    heat[7, 10] = 0.7
    heat[8, 1] = 0.2
    keypoints, scores = nms_top_k(heat, radius=2, top_k=2)
    torch.testing.assert_close(keypoints, torch.tensor([[3.0, 2.0], [10.0, 7.0]]))
    torch.testing.assert_close(scores, torch.tensor([0.9, 0.7]))
    assert len(nms_top_k(heat, radius=0, top_k=10)[0]) == 4
    assert len(nms_top_k(torch.zeros(4, 4), radius=1, top_k=5)[0]) == 0


def test_extract_pads_to_a_multiple_of_8_and_keeps_keypoints_inside(tiny_checkpoint):
    model = load_model(tiny_checkpoint)
    feats = extract(model, torch.rand(3, 21, 30), top_k=50, nms=1)
    n = len(feats["keypoints"])
    assert 0 < n <= 50 and feats["descriptors"].shape == (n, 16) and feats["scores"].shape == (n,)
    assert (feats["keypoints"][:, 0] < 30).all() and (feats["keypoints"][:, 1] < 21).all()
    np.testing.assert_allclose(np.linalg.norm(feats["descriptors"], axis=1), 1.0, rtol=1e-5)
    assert np.all(np.diff(feats["scores"]) <= 0)
    np.testing.assert_array_equal(feats["image_size"], [30, 21])


def test_missing_inputs_are_typed_errors(tiny_checkpoint, tmp_path):
    with pytest.raises(InputError, match="no such image folder"):
        list_images(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images found"):
        list_images(tmp_path / "empty")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(InputError, match="cannot read checkpoint"):
        load_model(tmp_path / "junk.pt")


def test_batched_extraction_matches_one_image_at_a_time(tiny_checkpoint):
    model = load_model(tiny_checkpoint)
    images = [torch.rand(3, 24, 32), torch.rand(3, 16, 40), torch.rand(3, 24, 32), torch.rand(3, 24, 32)]
    single = [extract(model, image, top_k=30, nms=1) for image in images]
    batched = dict(extract_images(model, range(4), lambda k: images[k], batch_size=2, top_k=30, nms=1))
    assert sorted(batched) == [0, 1, 2, 3]
    for k, features in enumerate(single):
        np.testing.assert_array_equal(batched[k]["keypoints"], features["keypoints"])
        np.testing.assert_allclose(batched[k]["descriptors"], features["descriptors"], atol=1e-5)
    pair = extract_batch(model, torch.stack([images[0], images[2]]), top_k=30, nms=1)
    np.testing.assert_array_equal(pair[1]["keypoints"], single[2]["keypoints"])


def test_extract_images_passes_load_errors_through(tiny_checkpoint):
    def load(k):
        if k == 1:
            raise InputError("cannot read image", path=f"img{k}", kind="unreadable_image")
        return torch.rand(3, 16, 16)

    results = dict(extract_images(load_model(tiny_checkpoint), range(3), load, batch_size=4, top_k=5))
    assert isinstance(results[1], InputError) and set(results[0]) >= {"keypoints", "descriptors"}


