import math

import pytest
import torch

from labelgen.testing.train_batches import synthetic_batches
from labelgen.train.losses import (
    GESSLoss,
    descriptor_loss,
    detection_loss,
    normal_loss,
    sample_at,
    segmentation_loss,
    stability_loss,
)
from labelgen.train.model.heads import MagnitudeClassifier, split_vector_field
from labelgen.train.train_recipe import LossConfig


def test_detection_loss_hand_value():
    p = torch.tensor([[[0.5, 0.9], [0.1, 0.2]]])
    y = torch.tensor([[[1.0, 0.0], [0.0, 0.0]]])
    valid = torch.tensor([[[True, True], [True, False]]])
    expected = -(200 * math.log(0.5 + 1e-4) + math.log(0.1 + 1e-4) + math.log(0.9 + 1e-4)) / 3
    assert detection_loss(p, y, valid).item() == pytest.approx(expected, rel=1e-5)


def test_detection_loss_clamps_probabilities_above_one():
    p, y, valid = torch.tensor([[[1.7]]]), torch.tensor([[[1.0]]]), torch.tensor([[[True]]])
    assert detection_loss(p, y, valid).item() == pytest.approx(-200 * math.log(1 + 1e-4), abs=1e-5)
    assert detection_loss(p, y, ~valid).item() == 0.0


def test_descriptor_loss_hand_value_with_exclusions():
    desc0 = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]]])
    desc1 = torch.tensor([[[0.6, 0.8], [0.0, 1.0], [1.0, 0.0]]])
    att0 = torch.tensor([[1.0, 2.0, 1.0]])
    att1 = torch.tensor([[1.0, 1.0, 1.0]])
    valid = torch.tensor([[True, True, False]])  # point 2 is neither an anchor nor a negative
    not_search = torch.eye(3, dtype=torch.bool)[None]
    # attention-scaled: x0 = (1,0), (0,2); x1 = (0.6,0.8), (0,1)
    t0 = 1 + math.sqrt(0.8) - math.sqrt(2.0)
    t1 = 1 + 1.0 - math.sqrt(1.8)
    w0, w1 = math.exp(1 / 15), math.exp(2 / 15)
    expected = (w0 * t0 + w1 * t1) / (w0 + w1)
    got = descriptor_loss(desc0, desc1, att0, att1, valid, not_search, margin=1.0, temperature=15.0)
    assert got.item() == pytest.approx(expected, rel=1e-5)


def test_descriptor_loss_not_search_removes_a_close_negative():
    desc0 = torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])
    desc1 = torch.tensor([[[1.0, 0.0], [1.0, 0.0]]])  # view-1 point 1 looks exactly like anchor 0
    ones, valid = torch.ones(1, 2), torch.tensor([[True, False]])
    near = torch.tensor([[[True, True], [True, True]]])
    assert descriptor_loss(desc0, desc1, ones, ones, valid, near).item() == 0.0  # no negative left
    far = torch.eye(2, dtype=torch.bool)[None]
    # anchor 0: positive ~0 (sqrt of the 1e-5 floor), negative 1 is invalid -> excluded too
    assert descriptor_loss(desc0, desc1, ones, ones, valid, far).item() == 0.0
    valid_both = torch.tensor([[True, True]])
    got = descriptor_loss(desc0, desc1, ones, ones, valid_both, far)
    # anchor 0: relu(1 + 0.00316 - 0.00316) = 1; anchor 1: relu(1 + sqrt2 - sqrt2) = 1
    assert got.item() == pytest.approx(1.0, abs=1e-4)


def test_sample_at_maps_pixel_centres_across_resolutions():
    h, w = 16, 32
    xs = torch.arange(w, dtype=torch.float32).expand(h, w)
    coarse = (torch.arange(w // 4, dtype=torch.float32) * 4 + 1.5).expand(h // 4, w // 4)
    pts = torch.tensor([[[5.0, 3.0], [17.0, 9.0], [26.0, 12.0]]])
    torch.testing.assert_close(sample_at(xs[None, None], pts, (h, w))[0, :, 0], pts[0, :, 0])
    torch.testing.assert_close(sample_at(coarse[None, None], pts, (h, w))[0, :, 0], pts[0, :, 0])


def test_normal_loss_hand_value():
    n = torch.zeros(1, 3, 1, 3)
    target = torch.zeros(1, 3, 1, 3)
    n[0, 0, 0, :] = 1.0  # all (1,0,0)
    target[0, 1, 0, 0] = 1.0  # (0,1,0): 90 degrees
    target[0, 0, 0, 1] = 1.0  # identical: ~0 (clamped)
    target[0, 0, 0, 2] = -1.0  # opposite, but not valid
    valid = torch.tensor([[[True, True, False]]])
    expected = (math.pi / 2 + math.acos(1 - 1e-6)) / 2
    assert normal_loss(n, target, valid).item() == pytest.approx(expected, rel=1e-5)


def test_normal_loss_gradient_is_finite_at_perfect_and_opposite_predictions():
    n = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1).repeat(1, 1, 1, 2).requires_grad_()
    target = torch.tensor([[1.0, -1.0], [0, 0], [0, 0]]).view(1, 3, 1, 2)
    normal_loss(n, target, torch.ones(1, 1, 2, dtype=torch.bool)).backward()
    assert torch.isfinite(n.grad).all()


def test_segmentation_loss_hand_value_ignores_255():
    logits = torch.zeros(1, 4, 1, 3)
    logits[0, 0, 0, 0] = 2.0
    target = torch.tensor([[[0, 2, 255]]])
    expected = (-math.log(math.exp(2) / (math.exp(2) + 3)) + math.log(4)) / 2
    assert segmentation_loss(logits, target).item() == pytest.approx(expected, rel=1e-5)
    assert segmentation_loss(logits, torch.full((1, 1, 3), 255)).item() == 0.0


def test_stability_loss_hand_value():
    pred = torch.tensor([[[0.5, 1.0, 0.2]]])
    target = torch.tensor([[[0.2, 1.0, 1.0]]])
    valid = torch.tensor([[[True, True, False]]])
    assert stability_loss(pred, target, valid).item() == pytest.approx(0.15, rel=1e-6)


def test_eq2_gradient_splits_into_orthogonal_radial_and_tangential_parts():
    torch.manual_seed(0)
    v = torch.randn(1, 3, 4, 5, requires_grad=True)
    target_n = torch.nn.functional.normalize(torch.randn(1, 3, 4, 5), dim=1)
    target_class = torch.randint(0, 4, (1, 4, 5))
    everywhere = torch.ones(1, 4, 5, dtype=torch.bool)
    classifier = MagnitudeClassifier()
    n, s = split_vector_field(v)
    l_seg = segmentation_loss(classifier(s), target_class)
    l_normal = normal_loss(n, target_n, everywhere)
    (g_seg,) = torch.autograd.grad(l_seg, v, retain_graph=True)
    (g_normal,) = torch.autograd.grad(l_normal, v, retain_graph=True)
    (g_total,) = torch.autograd.grad(l_seg + l_normal, v, retain_graph=True)
    n_d = n.detach()
    # radial part is parallel to n, tangential part is perpendicular to n, so the two are orthogonal
    torch.testing.assert_close(torch.linalg.cross(g_seg, n_d, dim=1), torch.zeros_like(v), atol=1e-7, rtol=0)
    torch.testing.assert_close((g_normal * n_d).sum(1), torch.zeros(1, 4, 5), atol=1e-7, rtol=0)
    torch.testing.assert_close((g_seg * g_normal).sum(1), torch.zeros(1, 4, 5), atol=1e-9, rtol=0)
    torch.testing.assert_close(g_total, g_seg + g_normal)
    # and the tangential part is (1/s)(I - n n^T) dL_normal/dn, as eq. 2 writes it
    n_leaf = n_d.clone().requires_grad_()
    (g_n,) = torch.autograd.grad(normal_loss(n_leaf, target_n, everywhere), n_leaf)
    projected = (g_n - (g_n * n_d).sum(1, keepdim=True) * n_d) / s.detach()
    torch.testing.assert_close(g_normal, projected)


def test_gess_loss_combines_the_five_terms():
    from labelgen.train.model import GESS
    from labelgen.train.train_recipe import ModelConfig

    batch = synthetic_batches(1, 2, hw=(32, 32))[0]
    model = GESS(ModelConfig(widths=[8, 16, 16, 32], depths=[1, 1, 1], fused=16, descriptor_dim=16))
    outputs = model(torch.cat([batch["view0"]["image"], batch["view1"]["image"]]))
    weights = LossConfig(det=1.0, des=2.0, normal=0.5, seg=1.0, sta=3.0)
    terms = GESSLoss(weights)(outputs, batch)
    assert set(terms) == {"det", "des", "normal", "seg", "sta", "total"}
    expected = terms["det"] + 2 * terms["des"] + 0.5 * terms["normal"] + terms["seg"] + 3 * terms["sta"]
    torch.testing.assert_close(terms["total"], expected)
    assert all(torch.isfinite(v) for v in terms.values())


def test_normal_term_is_averaged_over_normal_valid_not_sn_valid():
    """Spec v2: data without segmentation (sn_valid False everywhere) still supervises normals; the term
    depends on normal_valid alone."""
    from labelgen.train.model import GESS
    from labelgen.train.train_recipe import ModelConfig

    batch = synthetic_batches(1, 2, hw=(32, 32))[0]
    model = GESS(ModelConfig(widths=[8, 16, 16, 32], depths=[1, 1, 1], fused=16, descriptor_dim=16))
    outputs = model(torch.cat([batch["view0"]["image"], batch["view1"]["image"]]))
    for view in ("view0", "view1"):
        batch[view]["semantic"].fill_(255)
        batch[view]["sn_valid"].fill_(False)
    unlabelled = GESSLoss(LossConfig())(outputs, batch)["normal"]
    assert unlabelled > 0
    for view in ("view0", "view1"):
        batch[view]["normal_valid"].fill_(False)
    assert GESSLoss(LossConfig())(outputs, batch)["normal"] == 0
