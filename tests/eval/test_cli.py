import csv
import json
import os

import pytest

from labelgen.cli import main

from ..optional import POSELIB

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
    assert second["config"]["cache_entries_damaged"] == 0
    entry = min((tmp_path / "cache").rglob("*.npz"))
    entry.write_bytes(entry.read_bytes()[:-100])  # cut short: counted, described again, same results
    assert main(args) == 0
    third = json.loads((tmp_path / "results.json").read_text())
    assert third["config"]["cache_entries_damaged"] == 1 and third["per_pair"] == first["per_pair"]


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


@pytest.mark.parametrize("option, value", [("--auc-px", "nan"), ("--auc-px", "1,inf"), ("--ransac-px", "inf"),
                                           ("--ransac-px", "nan")])
def test_non_finite_thresholds_are_refused_before_any_work(hpatches, tmp_path, capsys, option, value):
    """--auc-px nan gave an AUC column of nan (null in results.json), --ransac-px inf a RANSAC that takes every
    match as an inlier."""
    argv = ["eval", "homography", "--root", str(hpatches), "--extractor", "sift", option, value,
            "--out", str(tmp_path / "o"), "--no-progress"]
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own refusal of a bad --auc-px
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2 and "finite positive" in err and "Traceback" not in err
    assert not (tmp_path / "o" / "results.json").exists()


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


def test_scene_b_into_scene_a_s_folder_is_evaluated_as_into_a_fresh_one(pose_manifest, pose_scene, tmp_path):
    """Same sample names, another root: the cache is keyed by content, so B's images are described."""
    from labelgen.io.megadepth import index_megadepth
    from labelgen.testing.eval_scenes import make_pose_scene

    scene_b = make_pose_scene(tmp_path / "b", seed=1)
    manifest_b = tmp_path / "b.jsonl"
    index_megadepth(scene_b.root, scene_info=scene_b.scene_info, trust_pickle=True,
                    require_depth=False).write(manifest_b)

    def evaluate(manifest, root, out):
        assert main(["eval", "pose", "--manifest", str(manifest), "--root", str(root), "--extractor", "sift",
                     "--out", str(out), "--no-progress"]) == 0
        return json.loads((out / "results.json").read_text())

    evaluate(pose_manifest, pose_scene.root, tmp_path / "E")
    shared = evaluate(manifest_b, scene_b.root, tmp_path / "E")
    fresh = evaluate(manifest_b, scene_b.root, tmp_path / "fresh")
    assert shared["config"]["images_extracted"] == 4 and shared["per_pair"] == fresh["per_pair"]
    assert shared["config"]["root"] == str(scene_b.root)


def test_a_second_eval_into_a_locked_folder_fails_at_once(hpatches, tmp_path, capsys):
    from labelgen.files.lock import exclusive

    with exclusive(tmp_path / "out", command="labelgen eval"):
        assert main(["eval", "homography", "--root", str(hpatches), "--extractor", "sift",
                     "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("labelgen eval: error: ") and f"another labelgen eval (pid {os.getpid()}) is writing" in err
    assert err.count("\n") == 1 and not (tmp_path / "out" / "results.json").exists()


def test_an_eval_into_a_folder_a_run_holds_names_the_run(hpatches, tmp_path, capsys):
    """It said "another labelgen eval is writing" whoever held the folder."""
    from labelgen.files.lock import exclusive

    with exclusive(tmp_path / "out"):  # as `labelgen run` holds its --out
        assert main(["eval", "homography", "--root", str(hpatches), "--extractor", "sift",
                     "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"another labelgen run (pid {os.getpid()}) is writing into this folder" in err and "eval is" not in err


@POSELIB
def test_estimator_and_matcher_choices(hpatches, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["eval", "homography", "--root", str(hpatches), "--extractor", "sift", "--estimator", "poselib",
                 "--matcher", "ratio:0.9", "--out", str(out), "--no-progress"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["config"]["estimator"] == "poselib" and results["config"]["matcher"] == "ratio:0.9"
    assert results["config"]["ransac_px"] == 3.0 and results["auc@5"] > 80
    assert main(["eval", "homography", "--root", str(hpatches), "--extractor", "sift", "--matcher", "ratio:2",
                 "--out", str(out)]) == 2
    assert "ratio must be a number in (0, 1]" in capsys.readouterr().err


def test_broken_precomputed_features_are_per_image_failures_naming_the_file(hpatches, tmp_path):
    import h5py
    import numpy as np

    root = tmp_path / "hp"
    (root / "v_bird").mkdir(parents=True)
    for path in (hpatches / "v_bird").iterdir():
        (root / "v_bird" / path.name).write_bytes(path.read_bytes())
    rng = np.random.default_rng(0)
    features = tmp_path / "f.h5"
    with h5py.File(features, "w") as h5:
        for k in range(1, 7):
            group = h5.create_group(f"v_bird/{k}.ppm")
            group["keypoints"] = rng.uniform(0, 150, (50, 2)).astype(np.float32)
            group["descriptors"] = rng.normal(size=(50, 8)).astype(np.float32)
        h5["v_bird/2.ppm/image_size"] = [320, 240, 3]
        h5["v_bird/3.ppm/image_size"] = [0, 0]
        del h5["v_bird/4.ppm/keypoints"]
        h5["v_bird/4.ppm/keypoints"] = np.full((50, 2), np.nan, np.float32)
        del h5["v_bird/5.ppm/descriptors"]
        h5["v_bird/5.ppm/descriptors"] = np.array([b"x"] * 50)
        del h5["v_bird/6.ppm/descriptors"]
        h5["v_bird/6.ppm/descriptors"] = rng.normal(size=(50, 16)).astype(np.float32)
    assert main(["eval", "homography", "--root", str(root), "--extractor", f"features:{features}",
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 1
    rows = json.loads((tmp_path / "o" / "results.json").read_text())["per_sequence"][0]["pairs"]
    failures = [row["failure"] for row in rows]
    assert all(failure["kind"] == "bad_features" and failure["path"] == str(features) for failure in failures)
    messages = [failure["message"] for failure in failures]
    assert "image_size must be [W, H]" in messages[0] and "two positive integers" in messages[1]
    assert "NaN" in messages[2] and "float or uint8" in messages[3] and "cannot be matched" in messages[4]
