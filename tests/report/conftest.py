"""Tiny synthetic labelled datasets for the report tests (written with the shards test writer)."""
import json

import numpy as np
import pytest

from labelgen.fields import STABILITY_VALID
from labelgen.shards.index import write_dataset

HW = (32, 48)


def make_sample(name: str, seed: int = 0, keypoints: bool = False, hw=HW) -> dict:
    """A writer dict: four class quadrants + an ignore strip, camera-facing normals, a stability ramp."""
    H, W = hw
    rng = np.random.default_rng(seed)
    semantic = np.zeros(hw, np.uint8)
    semantic[:H // 2, W // 2:] = 1
    semantic[H // 2:, :W // 2] = 2
    semantic[H // 2:, W // 2:] = 3
    semantic[:, :2] = 255
    normal = np.zeros(hw + (3,), np.float32)
    normal[..., 2] = -1.0
    border = np.zeros(hw, bool)
    border[1:-1, 1:-1] = True
    sample = {
        "name": name, "image": rng.integers(0, 256, hw + (3,), dtype=np.uint8),
        "depth": np.full(hw, 5.0, np.float32), "K": np.array([[40.0, 0, W / 2], [0, 40.0, H / 2], [0, 0, 1]]),
        "pose": None, "normal": normal, "normal_valid": border, "semantic": semantic,
        "stability": np.tile(np.linspace(0.2, 1.0, W, dtype=np.float32), (H, 1)), STABILITY_VALID: border,
    }
    if keypoints:
        sample["keypoints"] = rng.uniform(0, [W - 1, H - 1], (20, 2)).astype(np.float32)
        sample["keypoint_scores"] = rng.uniform(0, 1, 20).astype(np.float32)
    return sample


@pytest.fixture
def dataset_dir(tmp_path):
    """OUT with three samples (the second stores keypoints)."""
    out = tmp_path / "out"
    write_dataset(out, [make_sample(f"scene/{k:02d}", k, keypoints=k == 1) for k in range(3)], shard_size=2)
    return out


def run_report(**overrides) -> dict:
    """A report.json dict as `labelgen run` writes it, with one failure and one unmapped name."""
    report = {
        "samples_total": 4, "samples_written": 3, "samples_failed": 1, "num_shards": 2,
        "failures": [{"name": "scene/bad", "path": "/data/depths/bad<1>.h5", "kind": "truncated_h5",
                      "error": "InputError", "message": "file ends early & <b>unreadable</b>",
                      "hint": "re-download it", "shard": 1}],
        "index_problems": [{"name": "scene/gone", "path": "/data/imgs/gone.jpg", "kind": "missing_image",
                            "error": "InputError", "message": "no such file", "hint": None}],
        "class_pixels": {"volatile": 100, "stable": 600, "dynamic": 50, "short_term": 200, "ignore": 50},
        "unmapped": {"flying saucer": 321, "mystery-merged": 12},
        "stability_histogram": {"edges": np.linspace(0, 1, 21).tolist(), "counts": list(range(20))},
        "timings": {"index_s": 0.1, "load_s": 1.0, "label_s": 2.0, "write_s": 0.5, "wall_s": 4.0},
        "samples_per_s": 0.75, "bytes_per_sample": 12345.6, "device": "cpu", "scheduler": "synchronous",
        "config": {"output": {"size": [32, 48]}}, "spec": {"eps": 0.2, "gamma": 3.0},
    }
    report.update(overrides)
    return report


def write_run_report(out_dir, report: dict) -> None:
    (out_dir / "report.json").write_text(json.dumps(report))
