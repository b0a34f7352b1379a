import json

import numpy as np
import pytest

from labelgen.cli import main
from labelgen.eval.localization_io import read_poses

QUERIES = ("view004.jpg", "view005.jpg")


def _run(scene, out, *extra, reference=None):
    return main(["eval", "localization", "--images", str(scene.images),
                 "--reference", str(reference or scene.sparse), "--extractor", "sift", "--max-keypoints", "1000",
                 "--out", str(out), "--no-progress", *extra])


def _one_error_line(capsys, *parts):
    err = capsys.readouterr().err
    assert err.startswith("labelgen eval: error: ") and err.count("\n") == 1, err
    for part in parts:
        assert part in err, err


def _centre(pose):
    return -pose[:3, :3].T @ pose[:3, 3]


@pytest.fixture(scope="module")
def query_setup(colmap_scene, tmp_path_factory):
    """The scene's model without two views (the queries), their intrinsics, retrieval, truth and a condition."""
    import pycolmap

    from labelgen.eval.colmap_models import posed_model

    base = tmp_path_factory.mktemp("queries")
    reference = base / "reference"
    reference.mkdir()
    db_names = [name for name in colmap_scene.names if name not in QUERIES]
    posed_model(pycolmap.Reconstruction(str(colmap_scene.sparse)), db_names).write(str(reference))
    K = colmap_scene.K
    (base / "queries.txt").write_text("".join(
        f"{name} PINHOLE 320 240 {K[0, 0]} {K[1, 1]} {K[0, 2] + 0.5} {K[1, 2] + 0.5}\n" for name in QUERIES))
    # view003 is retrieved but has no intrinsics: a per-query failure row
    (base / "retrieval.txt").write_text("".join(f"{q} {d}\n" for q in (*QUERIES, "view003.jpg") for d in db_names))
    truth = {name: pose for name, pose in zip(colmap_scene.names, colmap_scene.poses)}
    lines = []
    for name in (*QUERIES, "view003.jpg"):  # the query without intrinsics has a truth: its failure counts
        rotation = pycolmap.Rotation3d(truth[name][:3, :3])
        x, y, z, w = rotation.quat
        lines.append(" ".join(map(str, [name, w, x, y, z, *truth[name][:3, 3]])))
    (base / "gt.txt").write_text("\n".join(lines) + "\n")
    (base / "night.txt").write_text(f"{QUERIES[1]}\n")
    return base, reference


def test_leave_one_out_sift_localises_every_view_within_the_finest_threshold(colmap_scene, tmp_path, capsys):
    out = tmp_path / "loo"
    assert _run(colmap_scene, out, "--leave-one-out") == 0
    assert "(0.25m,2deg) %" in capsys.readouterr().out
    result = json.loads((out / "results.json").read_text())
    assert result["queries"] == result["localized"] == 6 and result["config"]["mode"] == "leave_one_out"
    assert result["shares"]["all"] == {"0.25m,2deg": 100.0, "0.5m,5deg": 100.0, "5m,10deg": 100.0}
    for row in result["per_query"]:
        assert row["failure"] is None and row["position_error"] < 0.25 and row["rotation_error_deg"] < 2
        assert row["inliers"] >= 30
    poses = read_poses(out / "colmap" / result["poses"].split("/colmap/")[1])
    assert sorted(poses) == colmap_scene.names
    for name, pose in zip(colmap_scene.names, colmap_scene.poses):
        assert np.linalg.norm(_centre(poses[name]) - _centre(pose)) < 0.25
    assert (out / "localization.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_held_out_points_are_not_used_for_their_own_pose(colmap_scene, tmp_path, monkeypatch):
    """Each leave-one-out query is localised against a triangulation that does not contain it."""
    from labelgen.eval import localize

    seen = []
    original = localize.Localizer.triangulated

    def spy(self, held_out):
        model = original(self, held_out)
        seen.append((held_out, sorted(image.name for image in model.images.values())))
        return model

    monkeypatch.setattr(localize.Localizer, "triangulated", spy)
    assert _run(colmap_scene, tmp_path / "loo", "--leave-one-out", "--neighbours", "2") == 0
    assert {held_out for held_out, _ in seen} == set(colmap_scene.names)
    assert all(held_out not in names and len(names) == 5 for held_out, names in seen)


def test_queries_with_intrinsics_retrieval_truth_and_conditions(colmap_scene, query_setup, tmp_path):
    base, reference = query_setup
    out = tmp_path / "q"
    assert _run(colmap_scene, out, "--queries", str(base / "queries.txt"), "--retrieval",
                str(base / "retrieval.txt"), "--gt", str(base / "gt.txt"), "--condition",
                f"night={base / 'night.txt'}", reference=reference) == 0
    result = json.loads((out / "results.json").read_text())
    rows = {row["name"]: row for row in result["per_query"]}
    assert set(rows) == {*QUERIES, "view003.jpg"} and rows["view003.jpg"]["failure"]["kind"] == "no_intrinsics"
    assert all(rows[name]["failure"] is None and rows[name]["position_error"] < 0.25 for name in QUERIES)
    assert result["shares"]["all"]["0.25m,2deg"] == pytest.approx(200 / 3)  # the failed query counts
    assert result["shares"]["night"]["0.25m,2deg"] == 100.0 and result["counts"]["night"] == 1
    table = json.loads((out / "results.json").read_text())["config"]
    assert table["mode"] == "queries" and table["ransac_px"] == 12.0


def test_bad_localization_inputs_are_one_line(colmap_scene, query_setup, tmp_path, capsys):
    import pycolmap

    from labelgen.eval.colmap_models import posed_model

    base, reference = query_setup
    retrieval = tmp_path / "retrieval.txt"
    retrieval.write_text(f"{QUERIES[0]} view000.jpg\n{QUERIES[0]} {QUERIES[1]}\n")
    assert _run(colmap_scene, tmp_path / "a", "--queries", str(base / "queries.txt"), "--retrieval",
                str(retrieval), reference=reference) == 2
    _one_error_line(capsys, f"line 2: unknown image {QUERIES[1]}")
    bad_queries = tmp_path / "queries.txt"
    bad_queries.write_text(f"{QUERIES[0]} PINHOLE 320 240 100 100\n")
    assert _run(colmap_scene, tmp_path / "b", "--queries", str(bad_queries), "--retrieval",
                str(base / "retrieval.txt"), reference=reference) == 2
    _one_error_line(capsys, "line 1: PINHOLE takes 4 parameters", "got 2")
    single = tmp_path / "single"
    single.mkdir()
    posed_model(pycolmap.Reconstruction(str(colmap_scene.sparse)), ["view000.jpg"]).write(str(single))
    assert _run(colmap_scene, tmp_path / "c", "--leave-one-out", reference=single) == 2
    _one_error_line(capsys, "1 registered image(s)")
    assert _run(colmap_scene, tmp_path / "d") == 2
    _one_error_line(capsys, "--leave-one-out")
    main(["eval", "localization", "--images", str(tmp_path), "--reference", str(colmap_scene.sparse),
          "--leave-one-out", "--extractor", "sift", "--out", str(tmp_path / "e"), "--no-progress"])
    _one_error_line(capsys, "none of the model's images is under the image folder (e.g. view000.jpg)")


def test_without_truth_the_poses_are_written_and_no_share_is_claimed(colmap_scene, query_setup, tmp_path):
    base, reference = query_setup
    out = tmp_path / "q"
    assert _run(colmap_scene, out, "--queries", str(base / "queries.txt"), "--retrieval",
                str(base / "retrieval.txt"), reference=reference) == 0
    result = json.loads((out / "results.json").read_text())
    assert result["localized"] == 2 and result["scored"] == 0
    assert result["shares"]["all"] == {"0.25m,2deg": None, "0.5m,5deg": None, "5m,10deg": None}
    poses = read_poses(out / "colmap" / result["poses"].split("/colmap/")[1])
    truth = dict(zip(colmap_scene.names, colmap_scene.poses))
    assert sorted(poses) == sorted(QUERIES)
    assert all(np.linalg.norm(_centre(poses[name]) - _centre(truth[name])) < 0.25 for name in QUERIES)
