import json

import numpy as np
import pytest

from labelgen.cli import main
from labelgen.io.colmap import load_model

RESULT_KEYS = {"images", "registered", "points", "observations", "mean_track_length", "mean_reprojection_error_px",
               "median_rotation_error_deg", "max_rotation_error_deg", "median_centre_error", "max_centre_error",
               "track_lengths", "model", "database", "per_image", "per_pair", "config"}


def _run(scene, out, *extra):
    return main(["eval", "reconstruction", "--images", str(scene.images), "--extractor", "sift",
                 "--max-keypoints", "1000", "--out", str(out), "--no-progress", *extra])


def _one_error_line(capsys, *parts):
    err = capsys.readouterr().err
    assert err.startswith("labelgen eval: error: ") and err.count("\n") == 1, err
    for part in parts:
        assert part in err, err


def test_sift_reconstruction_registers_every_view_with_the_true_poses(colmap_scene, tmp_path, capsys):
    out = tmp_path / "rec"
    assert _run(colmap_scene, out, "--reference", str(colmap_scene.sparse)) == 0
    assert "track length" in capsys.readouterr().out
    result = json.loads((out / "results.json").read_text())
    assert set(result) == RESULT_KEYS and result["config"]["mode"] == "incremental_mapping"
    assert result["images"] == result["registered"] == 6
    assert result["mean_track_length"] > 2 and result["points"] > 100
    assert result["max_rotation_error_deg"] < 1.0
    assert all(row["failure"] is None and row["rotation_error_deg"] < 1.0 for row in result["per_image"])
    assert len(result["per_pair"]) == 15 and all(row["inliers"] > 15 for row in result["per_pair"])
    assert sum(result["track_lengths"].values()) == result["points"]
    model = load_model(out / "colmap" / result["model"].split("/colmap/")[1])
    assert model.num_reg_images() == 6 and model.num_points3D() == result["points"]
    assert (out / "track_length.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_folder_of_images_with_a_pair_list_and_default_cameras(colmap_scene, tmp_path):
    names = colmap_scene.names
    pairs = tmp_path / "pairs.txt"  # a chain and its skip-one links, one pair reversed and one repeated
    pairs.write_text("# hloc pairs\n" + "".join(f"{names[k]} {names[k + 1]}\n" for k in range(5))
                     + "".join(f"{names[k + 2]} {names[k]}\n" for k in range(4)) + f"{names[1]} {names[0]}\n")
    out = tmp_path / "rec"
    assert _run(colmap_scene, out, "--pairs", str(pairs), "--single-camera", "--ransac-px", "2") == 0
    result = json.loads((out / "results.json").read_text())
    assert len(result["per_pair"]) == 9 and result["registered"] == 6
    assert result["max_rotation_error_deg"] is None and result["mean_track_length"] > 2
    model = load_model(out / "colmap" / result["model"].split("/colmap/")[1])
    assert model.num_cameras() == 1 and model.camera(1).model.name == "SIMPLE_RADIAL"
    assert result["config"]["ransac_px"] == 2.0


def test_triangulation_at_the_reference_poses_and_a_damaged_database_from_an_earlier_run(colmap_scene, tmp_path):
    out = tmp_path / "tri"
    args = ("--reference", str(colmap_scene.sparse), "--triangulate")
    assert _run(colmap_scene, out, *args) == 0
    first = json.loads((out / "results.json").read_text())
    assert first["config"]["mode"] == "triangulation" and first["registered"] == 6
    assert first["points"] > 100 and first["mean_reprojection_error_px"] < 1.0
    database = out / "colmap" / first["database"].split("/colmap/")[1]
    database.write_bytes(database.read_bytes()[:5000])  # a run killed while writing it
    assert _run(colmap_scene, out, *args) == 0
    again = json.loads((out / "results.json").read_text())
    assert again["points"] == pytest.approx(first["points"], rel=0.02)  # COLMAP's threads may vary it a little
    assert again["config"]["images_extracted"] == 0


def test_a_pair_naming_an_unknown_image_is_one_line(colmap_scene, tmp_path, capsys):
    pairs = tmp_path / "pairs.txt"
    pairs.write_text(f"{colmap_scene.names[0]} {colmap_scene.names[1]}\n{colmap_scene.names[0]} nowhere.jpg\n")
    assert _run(colmap_scene, tmp_path / "out", "--pairs", str(pairs)) == 2
    _one_error_line(capsys, "line 2: unknown image nowhere.jpg", str(pairs))
    pairs.write_text(f"# nothing but a comment\n{colmap_scene.names[0]} {colmap_scene.names[0]}\n")
    assert _run(colmap_scene, tmp_path / "out", "--pairs", str(pairs)) == 2
    _one_error_line(capsys, "the pair list names no pair of two different images")
    pairs.write_text(f"{colmap_scene.names[0]}\n")
    assert _run(colmap_scene, tmp_path / "out", "--pairs", str(pairs)) == 2
    _one_error_line(capsys, "line 1: expected `name0 name1`, got 1 field(s)")


def test_a_truncated_or_single_image_reference_is_one_line(colmap_scene, tmp_path, capsys):
    import pycolmap

    from labelgen.eval.colmap_models import posed_model

    cut = tmp_path / "cut"
    cut.mkdir()
    for path in colmap_scene.sparse.iterdir():
        (cut / path.name).write_bytes(path.read_bytes())
    (cut / "images.bin").write_bytes((cut / "images.bin").read_bytes()[:-40])
    assert _run(colmap_scene, tmp_path / "a", "--reference", str(cut)) == 2
    _one_error_line(capsys, str(cut), "export the model again")
    single = tmp_path / "single"
    single.mkdir()
    posed_model(pycolmap.Reconstruction(str(colmap_scene.sparse)), [colmap_scene.names[0]]).write(str(single))
    assert _run(colmap_scene, tmp_path / "b", "--reference", str(single)) == 2
    _one_error_line(capsys, "1 registered image(s)", "at least 2")


def test_images_without_matches_register_nothing_and_exit_1(tmp_path, capsys):
    import cv2

    folder = tmp_path / "blank"
    folder.mkdir()
    for k in range(3):  # flat grey: no keypoints, so an empty match set
        cv2.imwrite(str(folder / f"{k}.png"), np.full((64, 64, 3), 128, np.uint8))
    out = tmp_path / "out"
    code = main(["eval", "reconstruction", "--images", str(folder), "--extractor", "sift", "--out", str(out),
                 "--no-progress"])
    assert code == 1
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith("labelgen eval: no image could be evaluated; the first "
                                                   "failure: [not_registered]")
    result = json.loads((out / "results.json").read_text())
    assert result["registered"] == 0 and result["model"] is None and result["per_pair"][0]["matches"] == 0


def test_a_locked_folder_and_bad_settings_fail_at_once(colmap_scene, tmp_path, capsys):
    from labelgen.files.lock import exclusive

    with exclusive(tmp_path / "out", command="labelgen eval"):
        assert _run(colmap_scene, tmp_path / "out") == 2
    _one_error_line(capsys, "is writing into this folder")
    assert _run(colmap_scene, tmp_path / "o2", "--triangulate") == 2
    _one_error_line(capsys, "--triangulate keeps the poses of a reference model")
    with pytest.raises(SystemExit):
        _run(colmap_scene, tmp_path / "o3", "--estimator", "poselib")


def test_a_gess_checkpoint_and_its_exported_features_give_the_same_database(colmap_scene, tiny_checkpoint,
                                                                             tmp_path):
    import pycolmap

    from labelgen.eval.colmap_models import posed_model
    from labelgen.eval.export_features import export_features

    images, reference = tmp_path / "images", tmp_path / "reference"  # three views: GESS on CPU is the cost
    images.mkdir()
    reference.mkdir()
    for name in colmap_scene.names[:3]:
        (images / name).write_bytes((colmap_scene.images / name).read_bytes())
    posed_model(pycolmap.Reconstruction(str(colmap_scene.sparse)), colmap_scene.names[:3]).write(str(reference))
    export_features(tiny_checkpoint, images, tmp_path / "f.h5", top_k=256, nms=2, batch_size=3, progress=False)
    out = tmp_path / "out"
    main(["eval", "reconstruction", "--images", str(images), "--reference", str(reference),
          "--triangulate", "--extractor", str(tiny_checkpoint), f"features:{tmp_path / 'f.h5'}",
          "--max-keypoints", "256", "--nms", "2", "--device", "cpu", "--out", str(out), "--no-progress"])
    results = json.loads((out / "results.json").read_text())["extractors"]
    direct, stored = results[str(tiny_checkpoint)], results[f"features:{tmp_path / 'f.h5'}"]
    assert [row["matches"] for row in direct["per_pair"]] == [row["matches"] for row in stored["per_pair"]]
    assert sum(row["matches"] for row in direct["per_pair"]) > 0
    assert direct["points"] == pytest.approx(stored["points"], rel=0.02)
