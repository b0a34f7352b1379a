import numpy as np

from labelgen.engine.stages import labels
from labelgen.ops import keypoints_torch
from labelgen.ops.keypoints import KeypointConfig, detect_keypoints
from labelgen.ops.keypoints_torch import detect_keypoints_batch


def textured(h, w, seed):
    return (np.random.default_rng(seed).random((h, w, 3)) * 255).astype(np.uint8)


def run_keypoints(monkeypatch, detector):
    """_add_keypoints on a CUDA config, with the batched torch call redirected to the CPU and recorded."""
    batches = []

    def on_cpu(images, config, device):
        batches.append((len(images), images[0].shape, str(device)))
        return detect_keypoints_batch(images, config, "cpu")

    # the stage imports keypoints_torch (and torch) only on a CUDA worker, so the batched call is patched there
    monkeypatch.setattr(keypoints_torch, "detect_keypoints_batch", on_cpu)
    samples = [{"image": textured(*shape, seed)} for seed, shape in enumerate([(40, 48), (32, 40), (40, 48), (40, 48)])]
    config = labels.LabelStageConfig(device="cuda", batch_size=2,
                                     keypoints=KeypointConfig(detector=detector, num_homographies=3))
    labels._add_keypoints(samples, config)
    return samples, batches, config.keypoints


def test_cuda_workers_batch_keypoints_by_image_size(monkeypatch):
    samples, batches, config = run_keypoints(monkeypatch, "shi_tomasi")
    assert sorted(batches) == [(1, (32, 40, 3), "cuda"), (1, (40, 48, 3), "cuda"), (2, (40, 48, 3), "cuda")]
    for sample in samples:
        xy, _ = detect_keypoints(sample["image"], config)
        dist = np.linalg.norm(xy[:, None] - sample["keypoints"][None], axis=-1)
        assert len(sample["keypoints"]) == len(sample["keypoint_scores"]) > 0
        assert (dist.min(axis=0) <= 1.0).mean() >= 0.95


def test_opencv_only_detectors_stay_on_the_cpu_of_a_cuda_worker(monkeypatch):
    samples, batches, config = run_keypoints(monkeypatch, "fast")
    assert batches == []
    for sample in samples:
        np.testing.assert_array_equal(sample["keypoints"], detect_keypoints(sample["image"], config)[0])
