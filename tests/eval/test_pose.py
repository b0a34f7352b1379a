import hashlib
import json

import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.eval.estimators import opencv_relative_pose
from labelgen.eval.extractors import OpenCVExtractor
from labelgen.eval.feature_layout import detection_camera
from labelgen.eval.features import FeatureSource
from labelgen.eval.pose import PoseProtocol, load_pose_pairs
from labelgen.io.manifest import read_manifest, write_manifest, write_pairs

from ..optional import POSELIB


def _sift(long_side=None):
    return OpenCVExtractor("sift", max_keypoints=1024, long_side=long_side)


def _evaluate(tmp_path, pairs, extractor, **settings):
    items = [item for pair in pairs if pair.failure is None for item in pair.items]
    source = FeatureSource(extractor, items, tmp_path / "cache", progress=False)
    return PoseProtocol(tmp_path, tmp_path, progress=False, **settings).evaluate(pairs, source)


def test_sift_recovers_the_known_relative_poses(pose_manifest, pose_scene, tmp_path):
    pairs = load_pose_pairs(pose_manifest, pose_scene.root)
    assert len(pairs) == len(pose_scene.pairs) == 5
    result = _evaluate(tmp_path, pairs, _sift())
    errors = np.array([row["error_deg"] for row in result["per_pair"]])
    assert np.median(errors) < 2.0 and errors.max() < 5.0
    assert all(row["inliers"] > 100 and row["failure"] is None for row in result["per_pair"])
    assert result["auc@20"] > 85 and result["auc@5"] <= result["auc@10"] <= result["auc@20"]


def test_a_wrong_ground_truth_pose_gives_a_large_error(pose_manifest, pose_scene, tmp_path):
    records = read_manifest(pose_manifest)
    angle = np.radians(30)
    turn = np.eye(4)
    turn[[0, 0, 2, 2], [0, 2, 0, 2]] = np.cos(angle), np.sin(angle), -np.sin(angle), np.cos(angle)
    records[1].pose = turn @ records[1].pose  # view001 rotated 30 degrees away from where it was rendered
    manifest = tmp_path / "wrong.jsonl"
    write_manifest(manifest, records)
    write_pairs(tmp_path / "wrong.pairs.jsonl", [(records[0].name, records[1].name, 0.5),
                                                 (records[0].name, records[2].name, 0.5)])
    rows = _evaluate(tmp_path, load_pose_pairs(manifest, pose_scene.root), _sift())["per_pair"]
    assert rows[0]["error_R_deg"] > 25 and rows[0]["error_deg"] > 25
    assert rows[1]["error_deg"] < 5


def test_resized_images_carry_K_along(pose_manifest, pose_scene, tmp_path):
    result = _evaluate(tmp_path, load_pose_pairs(pose_manifest, pose_scene.root), _sift(long_side=200))
    errors = np.array([row["error_deg"] for row in result["per_pair"]])
    assert np.median(errors) < 3.0
    digest = hashlib.sha256((pose_scene.root / pose_scene.images[0]).read_bytes()).hexdigest()
    cached = next((tmp_path / "cache").glob(f"sift-*/{digest[:2]}/{digest}.npz"))
    with np.load(cached) as features:
        np.testing.assert_array_equal(features["image_size"], [200, 150])
        np.testing.assert_array_equal(features["native_size"], [320, 240])
        K = detection_camera(pose_scene.K, dict(features)).K
    assert K[0, 0] == pytest.approx(pose_scene.K[0, 0] * 200 / 320)


def test_bad_pairs_and_images_are_recorded_as_failures(pose_manifest, pose_scene, tmp_path):
    records = read_manifest(pose_manifest)
    records[3].pose = None
    manifest = tmp_path / "m.jsonl"
    write_manifest(manifest, records)
    names = [record.name for record in records]
    write_pairs(tmp_path / "m.pairs.jsonl", [(names[0], names[1], 0.5), (names[0], "0015/nope", 0.5),
                                             (names[0], names[3], 0.5), (names[1], names[2], 0.5)])
    broken = tmp_path / "root"
    (broken / "Undistorted_SfM/0015/images").mkdir(parents=True)
    for record in records:
        (broken / record.image).write_bytes((pose_scene.root / record.image).read_bytes())
    (broken / records[2].image).write_bytes(b"\xff\xd8 truncated")
    pairs = load_pose_pairs(manifest, broken)
    rows = _evaluate(tmp_path, pairs, _sift())["per_pair"]
    assert [row["failure"] and row["failure"]["kind"] for row in rows] == [
        None, "unknown_sample", "no_pose", "unreadable_image"]
    assert all(row["error_deg"] == np.inf for row in rows[1:])
    assert json.dumps(rows[3]["failure"]) and rows[3]["failure"]["path"].endswith("view002.jpg")


def test_a_pair_without_baseline_is_its_own_failure_not_a_pose_miss(pose_manifest, pose_scene, tmp_path):
    """An image paired with itself, or two views from one place, has no translation direction: it used to be
    described and matched and then reported as no_pose_found (or scored t against a zero vector)."""
    records = read_manifest(pose_manifest)
    records[2].pose = records[2].pose.copy()
    records[2].pose[:3, :3] = np.eye(3)
    centre = -records[1].pose[:3, :3].T @ records[1].pose[:3, 3]
    records[2].pose[:3, 3] = -centre  # view002 turned about view001's centre: a pure rotation
    manifest = tmp_path / "m.jsonl"
    write_manifest(manifest, records)
    names = [record.name for record in records]
    write_pairs(tmp_path / "m.pairs.jsonl", [(names[0], names[1], 0.5), (names[1], names[1], 0.5),
                                             (names[1], names[2], 0.5)])
    pairs = load_pose_pairs(manifest, pose_scene.root)
    assert [pair.failure and pair.failure["kind"] for pair in pairs] == [None, "no_baseline", "no_baseline"]
    assert "twice" in pairs[1].failure["message"] and "share a camera centre" in pairs[2].failure["message"]
    rows = _evaluate(tmp_path, pairs, _sift())["per_pair"]
    assert rows[0]["failure"] is None and rows[1]["error_deg"] == np.inf and rows[1]["matches"] == 0


def test_too_few_matches_is_no_estimate():
    K = np.array([[100.0, 0, 50], [0, 100, 40], [0, 0, 1]])
    assert opencv_relative_pose(np.zeros((4, 2)), np.zeros((4, 2)), K, K, 0.5) is None


def test_missing_inputs_are_typed_errors(pose_manifest, pose_scene, tmp_path):
    with pytest.raises(InputError, match="data root"):
        load_pose_pairs(pose_manifest, tmp_path / "nowhere")
    with pytest.raises(InputError, match="no pairs file"):
        load_pose_pairs(pose_manifest, pose_scene.root, tmp_path / "none.jsonl")
    with pytest.raises(InputError, match="manifest not found"):
        load_pose_pairs(tmp_path / "missing.jsonl", pose_scene.root)


@POSELIB
def test_opencv_and_poselib_agree_on_the_synthetic_scene(pose_manifest, pose_scene, tmp_path):
    pairs = load_pose_pairs(pose_manifest, pose_scene.root)
    opencv = _evaluate(tmp_path, pairs, _sift())
    poselib = _evaluate(tmp_path, pairs, _sift(), estimator="poselib")
    for a, b in zip(opencv["per_pair"], poselib["per_pair"]):
        assert a["error_deg"] < 5 and b["error_deg"] < 5 and b["inliers"] > 100
    assert abs(opencv["auc@10"] - poselib["auc@10"]) < 15 and abs(opencv["auc@20"] - poselib["auc@20"]) < 8


def test_a_degenerate_pair_is_no_pose_not_an_error(pose_manifest, pose_scene, tmp_path):
    """240 matches on the x = 0 edge in three columns (an untrained model's output) make findEssentialMat's
    five-point polynomial degenerate; the pair is no_pose_found and the loop goes on."""
    pair = load_pose_pairs(pose_manifest, pose_scene.root)[0]
    rng = np.random.default_rng(0)
    points0 = np.c_[np.zeros(240), rng.integers(0, 240, 240)]
    points0[:20] = rng.uniform(0, 320, (20, 2))
    points1 = np.c_[rng.choice([0.0, 1.0, 2.0], 240), points0[:, 1] + rng.integers(-2, 3, 240)]
    features = [{"keypoints": p.astype(np.float32), "image_size": np.array([320, 240]),
                 "native_size": np.array([320, 240])} for p in (points0, points1)]
    matches = np.stack([np.arange(240)] * 2, axis=1)
    row = PoseProtocol(tmp_path, tmp_path).evaluate_pair(pair, *features, matches)
    assert row["failure"]["kind"] == "no_pose_found" and row["error_deg"] == np.inf and row["matches"] == 240


# matches of an untrained GESS on a synthetic pair (x 10 px): cv2.findEssentialMat asserts inside its solver
DEGENERATE0 = [[515, -75], [615, 85], [535, 75], [-295, 455], [365, 165], [615, 165], [565, -305], [355, -145], [135, 325], [-65, -255], [435, 455], [-615, -445], [-75, -15], [-485, 365], [55, -145], [285, 455], [-165, -15], [435, -215], [475, -315], [-545, 215], [-155, -245], [615, -115], [285, -305], [25, 265], [-35, 95], [-515, -145], [275, 105], [-85, -455], [-395, 185], [-85, 85], [-145, 455], [255, -5], [-615, 405], [255, -455], [-615, -35], [-275, -265], [-565, 45]]
DEGENERATE1 = [[395, 5], [615, 185], [475, 185], [-135, 455], [275, 345], [615, 315], [555, 65], [205, -45], [445, -295], [-275, -115], [-315, 455], [-615, -455], [-345, -155], [545, -225], [-295, 175], [375, 455], [-405, 185], [285, -145], [295, -255], [-555, 155], [-385, -85], [615, -215], [-5, 305], [115, -205], [-205, 285], [-445, -315], [145, 285], [-225, -455], [55, -295], [-295, 285], [-215, 455], [105, 145], [-615, 405], [-455, -455], [-615, 215], [-75, 125], [-565, 95]]


def test_matches_that_fail_inside_opencv_are_no_estimate():
    K = np.array([[115.2, 0, 0], [0, 115.2, 0], [0, 0, 1]])
    points0, points1 = np.array(DEGENERATE0) / 10.0, np.array(DEGENERATE1) / 10.0
    assert opencv_relative_pose(points0, points1, K, K, 0.5) is None
