"""A COLMAP model without dense depth (no MVS): kept by `labelgen index colmap --allow-missing-depth`, evaluated
by `labelgen eval pose`; and the depth scale its sparse points give (issue 28 item 9)."""
import json

import numpy as np
import pytest

from labelgen.cli import main
from labelgen.io.colmap import load_tables
from labelgen.io.manifest import read_manifest
from labelgen.io.sfm_scale import depth_scale, model_points, observed_points, scale_summary

pycolmap = pytest.importorskip("pycolmap")


@pytest.fixture(scope="module")
def colmap_scene(tmp_path_factory):
    from labelgen.testing.sparse_scene import make_sparse_scene

    return make_sparse_scene(tmp_path_factory.mktemp("colmap") / "root")


def index(scene, out, *flags) -> int:
    return main(["index", "colmap", "--root", str(scene.root), "--images", scene.images, *flags, "--out", str(out)])


def test_allow_missing_depth_keeps_the_images_marked_without_depth(colmap_scene, tmp_path, capsys):
    out = tmp_path / "m.jsonl"
    assert index(colmap_scene, out) == 1
    printed = capsys.readouterr().out
    assert "problems: 4 (missing_depth 4)" in printed
    assert "no usable sample found; the first problem: [missing_depth]" in printed
    assert "labelgen index colmap --allow-missing-depth" in printed   # it was MegaDepth's hint
    assert index(colmap_scene, out, "--allow-missing-depth") == 0
    printed = capsys.readouterr().out
    assert "samples: 4  pairs: 6  problems: 0 (none)" in printed
    assert "4 of 4 samples have no depth map (depth null in the manifest)" in printed
    records = read_manifest(out)
    assert [r.name for r in records] == ["view000", "view001", "view002", "view003"]
    assert all(r.depth is None and r.depth_format is None and r.pose is not None for r in records)
    np.testing.assert_allclose(records[2].pose, colmap_scene.scene.poses[2], atol=1e-12)


def test_eval_pose_evaluates_a_manifest_without_depth(colmap_scene, tmp_path, capsys):
    manifest = tmp_path / "m.jsonl"
    assert index(colmap_scene, manifest, "--allow-missing-depth") == 0
    out = tmp_path / "eval"
    assert main(["eval", "pose", "--manifest", str(manifest), "--root", str(colmap_scene.root), "--extractor", "sift",
                 "--max-keypoints", "1000", "--out", str(out), "--no-progress"]) == 0
    result = json.loads((out / "results.json").read_text())
    assert result["pairs"] == 6 and result["auc@20"] > 50
    assert all(row["failure"] is None and row["inliers"] > 50 for row in result["per_pair"])


def test_depth_scale_is_the_median_ratio_at_the_observed_pixels():
    depth = np.zeros((4, 6), np.float32)
    depth[1, 2], depth[2, 3], depth[3, 5] = 4.0, 9.0, 30.0
    points = np.array([[2.9, 1.1, 2.0],    # pixel (1, 2): 4 / 2 = 2
                       [3.0, 2.99, 3.0],   # pixel (2, 3): 9 / 3 = 3
                       [5.5, 3.5, 10.0],   # pixel (3, 5): 30 / 10 = 3
                       [0.5, 0.5, 1.0],    # invalid depth there: not counted
                       [6.0, 1.0, 1.0],    # u = 6 lies right of the image
                       [-0.1, 1.0, 1.0]], np.float32)
    assert depth_scale(depth, points) == {"ratio": 3.0, "q25": 2.5, "q75": 3.0, "points": 3}
    assert depth_scale(depth, points[3:]) is None
    assert scale_summary({}) is None
    summary = scale_summary({"b": {"ratio": 3.0}, "a": {"ratio": 1.0}, "c": {"ratio": 2.5}})
    assert (summary["images"], summary["median"], summary["min"], summary["max"]) == (3, 2.5, 1.0, 3.0)
    assert list(summary["per_image"]) == ["a", "b", "c"]


def test_the_points_of_each_record_come_from_its_model(colmap_scene, tmp_path, caplog):
    assert index(colmap_scene, tmp_path / "m.jsonl", "--allow-missing-depth") == 0
    lines = [json.loads(line) for line in (tmp_path / "m.jsonl").read_text().splitlines()]
    model = pycolmap.Reconstruction(str(colmap_scene.root / "sparse"))
    points = model_points(colmap_scene.root, lines)
    assert sorted(points) == ["view000", "view001", "view002", "view003"]
    pose = colmap_scene.scene.poses[1]
    seen = points["view001"]
    assert seen.dtype == np.float32 and seen.shape == (model.images[2].num_points3D, 3)
    xyz = np.array([colmap_scene.points[p.point3D_id] for p in model.images[2].get_observation_points2D()])
    np.testing.assert_allclose(seen[:, 2], xyz @ pose[2, :3] + pose[2, 3], rtol=1e-6)
    uv = np.array([p.xy for p in model.images[2].get_observation_points2D()], np.float32)
    np.testing.assert_array_equal(seen[:, :2], uv)
    text = tmp_path / "text"
    text.mkdir()
    model.write_text(str(text))   # the text model's tables (read through pycolmap) give the same points
    np.testing.assert_allclose(observed_points(load_tables(text), 1), seen, rtol=1e-6)
    lines[0]["source"]["image_id"] = 99
    lines[1]["source"] = {"colmap": "elsewhere", "image_id": 2}
    with caplog.at_level("WARNING", logger="labelgen.io"):
        assert sorted(model_points(colmap_scene.root, lines)) == ["view002", "view003"]
    assert "first view000: the COLMAP model sparse lacks their image id" in caplog.text
    assert "no depth scale check for the 1 sample(s) of the COLMAP model elsewhere" in caplog.text
