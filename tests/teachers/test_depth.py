"""MoGe-2's metric depth in the run (teachers.depth: moge, and for samples without a depth file) end to end
with the tiny MoGe-2: labels, verify, the depth source of each sample, the cache."""
import json

import h5py
import numpy as np
import yaml

import labelgen
from labelgen.cli import main
from labelgen.io.images import read_image_file
from labelgen.io.manifest import read_manifest, write_manifest
from labelgen.shards.verify import verify_dataset
from labelgen.teachers.moge import MoGeNormals
from labelgen.teachers.teacher_section import NormalsTeacherConfig


def recipe(tmp_path, moge, name, depth=None):
    path = tmp_path / f"{name}.yaml"
    teachers = {"normals": {"model": "moge", "checkpoint": str(moge), "num_tokens": 64, "batch_size": 2}}
    if depth:
        teachers["depth"] = depth
    path.write_text(yaml.safe_dump({"input": {"kind": "manifest"}, "output": {"shard_size": 3},
                                    "keypoints": {"num_homographies": 2}, "teachers": teachers,
                                    "engine": {"scheduler": "threads", "workers": 1, "batch_size": 2}}))
    return path


def labelgen_run(path, out, root, manifest, *flags) -> int:
    return main(["run", str(path), "--root", str(root), "--manifest", str(manifest), "--out", str(out),
                 "--no-progress", *flags])


def report(out) -> dict:
    return json.loads((out / "report.json").read_text())


def depth_sources(out) -> dict:
    """name -> the sample's recorded depth source."""
    dataset = labelgen.open_dataset(out)
    return {name: json.loads(dataset.group(dataset.index_of(name)).attrs["sources"])["depth"]
            for name in dataset.names}


def shard_provenance(out) -> dict:
    with h5py.File(next((out / "shards").glob("*.h5"))) as shard:
        return json.loads(shard.attrs["teachers"])


def moge_depth(checkpoint, root, record) -> np.ndarray:
    """MoGe-2's depth of one record, straight from the model with the FoV of the record's K."""
    image = read_image_file(root / record.image)[0]
    teacher = MoGeNormals(NormalsTeacherConfig(model="moge", num_tokens=64), checkpoint, "cpu")
    return teacher.predict(image[None], K=np.asarray(record.K)[None])[0]["depth"]


def test_teachers_depth_moge_labels_every_image_with_moge_s_depth_and_records_it(demo_tree, moge_checkpoint,
                                                                                  tmp_path):
    root, manifest = demo_tree
    out = tmp_path / "out"
    assert labelgen_run(recipe(tmp_path, moge_checkpoint[0], "every", depth="moge"), out, root, manifest) == 0
    assert verify_dataset(out) == []
    done = report(out)
    assert done["samples_written"] == 6 and done["failures"] == []
    assert done["teachers"]["normals"] == {"computed": 6, "cached": 0, "damaged": 0, "depth": 6}
    assert shard_provenance(out)["depth"] == {"teacher": "normals", "for": "every image"}
    sources = depth_sources(out)
    assert all(source.startswith("teacher moge (checkpoint sha256 ") and source.endswith("FoV of K")
               for source in sources.values()), sources
    dataset = labelgen.open_dataset(out)
    record = read_manifest(manifest)[0]
    stored = dataset[record.name]["depth"]
    expected = moge_depth(moge_checkpoint[0], root, record)
    np.testing.assert_allclose(stored, expected, rtol=1e-6)
    assert (stored > 0).mean() > 0.5
    assert dataset[record.name]["stability"].shape == stored.shape

    again = tmp_path / "again"   # another folder, the same cache: no forward, the same depth
    assert labelgen_run(recipe(tmp_path, moge_checkpoint[0], "every", depth="moge"), again, root, manifest,
                        "--teacher-cache", str(out / "teacher_cache")) == 0
    assert report(again)["teachers"]["normals"] == {"computed": 0, "cached": 6, "damaged": 0, "depth": 6}
    np.testing.assert_array_equal(labelgen.open_dataset(again)[record.name]["depth"], stored)


def test_a_sample_without_a_depth_file_takes_moge_s_depth_the_others_keep_theirs(demo_tree, moge_checkpoint,
                                                                                tmp_path):
    root, manifest = demo_tree
    records = read_manifest(manifest)
    for record in records[::3]:
        record.depth = record.depth_format = None
    partial = tmp_path / "partial.jsonl"
    write_manifest(partial, records)
    out = tmp_path / "out"
    assert labelgen_run(recipe(tmp_path, moge_checkpoint[0], "missing"), out, root, partial) == 0
    assert verify_dataset(out) == []
    done = report(out)
    assert done["samples_written"] == 6 and done["failures"] == []
    assert done["teachers"]["normals"]["depth"] == 2
    assert shard_provenance(out)["depth"] == {"teacher": "normals", "for": "images without a depth file"}
    sources = depth_sources(out)
    without = {record.name for record in records[::3]}
    assert {name for name, source in sources.items() if source.startswith("teacher moge")} == without
    assert all(sources[r.name] == str((root / r.depth).resolve()) for r in records if r.name not in without)
    dataset = labelgen.open_dataset(out)
    np.testing.assert_allclose(dataset[records[0].name]["depth"], moge_depth(moge_checkpoint[0], root, records[0]),
                               rtol=1e-6)


def test_without_moge_normals_a_sample_without_depth_fails_as_before(demo_tree, tmp_path):
    root, manifest = demo_tree
    records = read_manifest(manifest)
    records[0].depth = records[0].depth_format = None
    partial = tmp_path / "partial.jsonl"
    write_manifest(partial, records)
    path = tmp_path / "plain.yaml"
    path.write_text(yaml.safe_dump({"input": {"kind": "manifest"}, "output": {"shard_size": 3},
                                    "keypoints": {"enabled": False},
                                    "engine": {"scheduler": "threads", "workers": 1}}))
    out = tmp_path / "out"
    assert labelgen_run(path, out, root, partial) == 0
    failures = report(out)["failures"]
    assert [(f["name"], f["kind"]) for f in failures] == [(records[0].name, "missing_depth")]
    assert "teachers.normals.model=moge" in failures[0]["hint"]


def megadepth_recipe(tmp_path, moge=None):
    from labelgen.demo.dataset import SCENE_INFO_DIR

    path = tmp_path / "megadepth.yaml"
    recipe_ = {"input": {"kind": "megadepth", "scene_info": SCENE_INFO_DIR, "trust_pickle": True,
                         "segmentation": "segmentation", "allow_missing_depth": True},
               "output": {"shard_size": 3}, "keypoints": {"num_homographies": 2},
               "engine": {"scheduler": "threads", "workers": 1, "batch_size": 2}}
    if moge is not None:
        recipe_["teachers"] = {"normals": {"model": "moge", "checkpoint": str(moge), "num_tokens": 64,
                                           "batch_size": 2}}
    path.write_text(yaml.safe_dump(recipe_))
    return path


def test_the_megadepth_kind_keeps_images_without_depth_for_moge_s_depth(demo_copy, moge_checkpoint, tmp_path):
    root, manifest = demo_copy
    records = read_manifest(manifest)
    for record in records[::3]:   # as in MegaDepth, where some images of a scene have no depth map
        (root / record.depth).unlink()
    out = tmp_path / "out"
    assert main(["run", str(megadepth_recipe(tmp_path, moge_checkpoint[0])), "--root", str(root), "--out", str(out),
                 "--no-progress"]) == 0
    assert verify_dataset(out) == []
    assert report(out)["samples_written"] == 6 and report(out)["teachers"]["normals"]["depth"] == 2
    sources = depth_sources(out)
    assert {name for name, source in sources.items() if source.startswith("teacher moge")} == \
        {record.name for record in records[::3]}


def test_allow_missing_depth_without_a_depth_teacher_is_a_config_error(demo_tree, tmp_path, capsys):
    root, _ = demo_tree
    assert main(["run", str(megadepth_recipe(tmp_path)), "--root", str(root), "--out", str(tmp_path / "out"),
                 "--no-progress"]) != 0
    err = capsys.readouterr().err
    assert "input.allow_missing_depth" in err and "teachers.normals.model=moge" in err
