import csv
import json

import pytest

from labelgen.cli import main

POSE_KEYS = {"auc@5", "auc@10", "auc@20", "pairs", "per_pair", "config"}
PAIR_KEYS = {"name0", "name1", "error_deg", "error_R_deg", "error_t_deg", "matches", "inliers", "failure"}


def test_eval_pose_with_two_extractors_gives_one_table(pose_manifest, pose_scene, tmp_path, capsys):
    out = tmp_path / "pose"
    code = main(["eval", "pose", "--manifest", str(pose_manifest), "--root", str(pose_scene.root),
                 "--extractor", "sift", "--extractor", "orb", "--max-keypoints", "1000", "--out", str(out),
                 "--no-progress"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "AUC@5" in printed and "\nsift " in printed and "\norb " in printed
    results = json.loads((out / "results.json").read_text())
    assert [row["extractor"] for row in results["table"]] == ["sift", "orb"]
    for name, result in results["extractors"].items():
        assert set(result) == POSE_KEYS and result["pairs"] == 5
        assert all(set(row) == PAIR_KEYS for row in result["per_pair"])
        assert result["config"]["extractor"] == name and result["config"]["ransac_px"] == 0.5
    with open(out / "pairs.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 10 and {row["extractor"] for row in rows} == {"sift", "orb"}
    assert (out / "pose_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_eval_pose_one_extractor_writes_the_issue_schema_and_resumes(pose_manifest, pose_scene, tmp_path):
    args = ["eval", "pose", "--manifest", str(pose_manifest), "--root", str(pose_scene.root),
            "--pairs", str(pose_manifest.with_name("md1500.pairs.jsonl")), "--extractor", "sift",
            "--resize", "256", "--out", str(tmp_path), "--no-progress"]
    assert main(args) == 0
    first = json.loads((tmp_path / "results.json").read_text())
    assert set(first) == POSE_KEYS and first["config"]["resize"] == 256
    assert first["config"]["images_extracted"] == 4
    assert main(args) == 0
    second = json.loads((tmp_path / "results.json").read_text())
    assert second["config"]["images_extracted"] == 0  # every image from the cache
    assert second["auc@5"] == first["auc@5"] and second["per_pair"] == first["per_pair"]


def test_eval_homography_schema_and_plot(hpatches, tmp_path, capsys):
    code = main(["eval", "homography", "--root", str(hpatches), "--extractor", "sift", "--auc-px", "1,2,3,5",
                 "--out", str(tmp_path), "--no-progress"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "MMA@3" in printed and "AUC@2" in printed
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {"mma", "auc@1", "auc@2", "auc@3", "auc@5", "sequences", "i", "v", "per_sequence",
                            "config"}
    assert list(results["mma"]) == [str(t) for t in range(1, 11)] and results["sequences"] == 4
    assert results["config"]["excluded"][-1] == "v_talent"
    assert (tmp_path / "mma.png").read_bytes()[:4] == b"\x89PNG"


def test_eval_with_a_gess_checkpoint_and_features(tiny_checkpoint, small_hpatches, tmp_path):
    code = main(["eval", "homography", "--root", str(small_hpatches),
                 "--extractor", str(tiny_checkpoint), "orb", "--max-keypoints", "64", "--device", "cpu",
                 "--out", str(tmp_path), "--no-progress"])
    assert code == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert list(results["extractors"]) == [str(tiny_checkpoint), "orb"]
    assert [row["split"] for row in results["table"]] == ["all", "i", "v"] * 2


def test_bad_inputs_exit_2_with_the_path(hpatches, pose_manifest, tmp_path, capsys):
    assert main(["eval", "homography", "--root", str(hpatches), "--extractor", "surf",
                 "--out", str(tmp_path)]) == 2
    assert "unknown extractor 'surf'" in capsys.readouterr().err
    assert main(["eval", "homography", "--root", str(tmp_path / "none"), "--extractor", "sift",
                 "--out", str(tmp_path)]) == 2
    assert "none: HPatches folder not found" in capsys.readouterr().err
    assert main(["eval", "pose", "--manifest", str(pose_manifest), "--root", str(tmp_path), "--extractor",
                 str(tmp_path / "missing.pt"), "--out", str(tmp_path)]) == 2
    assert "missing.pt: checkpoint not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["eval", "homography", "--root", str(hpatches), "--extractor", "sift", "--auc-px", "0,x",
              "--out", str(tmp_path)])


def test_nothing_evaluable_exits_1(hpatches, tmp_path, capsys):
    root = tmp_path / "hp"
    (root / "v_empty").mkdir(parents=True)
    assert main(["eval", "homography", "--root", str(root), "--extractor", "sift",
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 1
    results = json.loads((tmp_path / "o" / "results.json").read_text())
    kinds = {row["failure"]["kind"] for row in results["per_sequence"][0]["pairs"]}
    assert kinds == {"missing_homography"} and results["auc@5"] == 0.0


def test_eval_pose_with_a_wrong_root_prints_the_first_failure(pose_manifest, tmp_path, capsys):
    wrong = tmp_path / "not_the_root"
    wrong.mkdir()
    assert main(["eval", "pose", "--manifest", str(pose_manifest), "--root", str(wrong), "--extractor", "orb",
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 1
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith(f"labelgen eval: no pair could be evaluated; the first failure: [missing_image] {wrong}/")
    assert last.endswith(f"every failure is in {tmp_path / 'o' / 'results.json'}")
