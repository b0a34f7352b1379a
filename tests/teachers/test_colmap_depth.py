"""A COLMAP model without dense depth in `labelgen run` (issue 28 item 9): its images are labelled with
MoGe-2's depth, and the model's sparse points check that depth's scale, per image, in the run report."""
import json

import numpy as np
import pytest
import yaml

import labelgen
from labelgen.cli import main

pytest.importorskip("pycolmap")


@pytest.fixture(scope="module")
def colmap_scene(tmp_path_factory):
    from labelgen.testing.sparse_scene import make_sparse_scene

    return make_sparse_scene(tmp_path_factory.mktemp("colmap") / "root")


def recipe(tmp_path, scene, moge=None):
    path = tmp_path / "colmap.yaml"
    config = {"input": {"kind": "colmap", "images": scene.images, "allow_missing_depth": True, "normals": "depth"},
              "output": {"shard_size": 3, "long_side": None}, "keypoints": {"enabled": False},
              "engine": {"scheduler": "threads", "workers": 1}}
    if moge is not None:
        config["teachers"] = {"normals": {"model": "moge", "checkpoint": str(moge), "num_tokens": 64,
                                          "batch_size": 2}}
    path.write_text(yaml.safe_dump(config))
    return path


def expected_scale(scene, k: int, depth: np.ndarray) -> tuple[float, int]:
    """Median over the points view k sees of depth at the pixel holding their projection / their depth."""
    pose, K = scene.scene.poses[k], scene.scene.K
    xyz = np.array(list(scene.points.values()))
    cam = xyz @ pose[:3, :3].T + pose[:3, 3]
    uv = cam[:, :2] / cam[:, 2:] * K[[0, 1], [0, 1]] + K[:2, 2]
    h, w = depth.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    measured = depth[np.floor(uv[inside, 1]).astype(int), np.floor(uv[inside, 0]).astype(int)]
    valid = measured > 0
    return float(np.median(measured[valid] / cam[inside, 2][valid])), int(valid.sum())


def test_allow_missing_depth_without_a_depth_teacher_is_refused_in_one_line(colmap_scene, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(recipe(tmp_path, colmap_scene)), "--root", str(colmap_scene.root), "--out", str(out),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "input.allow_missing_depth" in err and "set teachers.normals.model=moge" in err


def test_moge_labels_a_model_without_depth_and_the_sfm_points_check_its_scale(colmap_scene, moge_checkpoint,
                                                                              tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(recipe(tmp_path, colmap_scene, moge_checkpoint[0])), "--root", str(colmap_scene.root),
                 "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    assert report["samples_written"] == 4 and report["teachers"]["normals"]["depth"] == 4
    scale = report["depth_scale"]
    assert scale["images"] == 4 and sorted(scale["per_image"]) == ["view000", "view001", "view002", "view003"]
    dataset = labelgen.open_dataset(out)
    for k, name in enumerate(sorted(scale["per_image"])):
        ratio, points = expected_scale(colmap_scene, k, dataset[name]["depth"])
        entry = scale["per_image"][name]
        assert entry["points"] == points > 50
        np.testing.assert_allclose(entry["ratio"], ratio, rtol=1e-5)
        assert entry["q25"] <= entry["ratio"] <= entry["q75"]
    ratios = [entry["ratio"] for entry in scale["per_image"].values()]
    np.testing.assert_allclose([scale["median"], scale["min"], scale["max"]],
                               [np.median(ratios), min(ratios), max(ratios)])
    assert f"depth scale: MoGe-2's depth / the COLMAP points' depth: median {scale['median']:.3g} over 4" in printed
    html = (out / "report.html").read_text()
    assert "Depth scale" in html and "view003" in html


def test_a_manifest_of_the_model_is_checked_where_moge_gives_the_depth_only(colmap_scene, moge_checkpoint, tmp_path):
    """`labelgen index colmap` then `labelgen run --manifest`: the records' source names the model. Images with a
    depth map keep it (no MoGe depth, nothing to check); those without get MoGe's, checked."""
    from labelgen.io.colmap import index_colmap
    from labelgen.io.manifest import write_manifest

    result = index_colmap(colmap_scene.root, images=colmap_scene.images, require_depth=False)
    depth_dir = colmap_scene.root / "npy_depth"
    depth_dir.mkdir(exist_ok=True)
    for record in result.records[:2]:
        np.save(depth_dir / f"{record.name}.npy", np.full((120, 160), 3.0, np.float32))
        record.depth, record.depth_format = f"npy_depth/{record.name}.npy", "npy"
    manifest = tmp_path / "m.jsonl"
    write_manifest(manifest, result.records)
    config = yaml.safe_load(recipe(tmp_path, colmap_scene, moge_checkpoint[0]).read_text())
    config["input"] = {"kind": "manifest", "normals": "depth"}
    path = tmp_path / "manifest.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tmp_path / "out"
    assert main(["run", str(path), "--root", str(colmap_scene.root), "--manifest", str(manifest), "--out", str(out),
                 "--no-progress"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["samples_written"] == 4 and report["teachers"]["normals"]["depth"] == 2
    assert sorted(report["depth_scale"]["per_image"]) == ["view002", "view003"]
