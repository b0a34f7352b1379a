"""The teacher stage end to end through `labelgen run` with the tiny real models, and run_teachers alone
with user `module:factory` teachers."""
import json
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

import labelgen
from labelgen.cli import main
from labelgen.errors import ConfigError, TeacherError
from labelgen.io.sample import RawSample
from labelgen.shards.verify import verify_dataset
from labelgen.taxonomy import default_taxonomy
from labelgen.teachers.registry import resolve_teacher
from labelgen.teachers.stage import TeacherStage, run_teachers
from labelgen.teachers.teacher_section import NormalsTeacherConfig, SegmentationTeacherConfig

from .tiny import save_tiny_moge


def recipe(tmp_path, moge, mask2former, **spec) -> Path:
    path = tmp_path / f"teachers-{len(list(tmp_path.glob('teachers-*.yaml')))}.yaml"
    path.write_text(yaml.safe_dump({
        "input": {"kind": "manifest"},
        "output": {"shard_size": 2},
        "spec": spec,
        "keypoints": {"num_homographies": 2},
        "teachers": {"normals": {"model": "moge", "checkpoint": str(moge), "num_tokens": 64, "batch_size": 2},
                     "segmentation": {"model": "mask2former", "checkpoint": str(mask2former), "batch_size": 2,
                                      "threshold": 0.5, "overlap_mask_area_threshold": 0.0}},
        "engine": {"scheduler": "threads", "workers": 1, "batch_size": 2}}))
    return path


def labelgen_run(path, out, demo_tree, *flags) -> int:
    root, manifest = demo_tree
    return main(["run", str(path), "--root", str(root), "--manifest", str(manifest), "--out", str(out),
                 "--no-progress", *flags])


def report(out) -> dict:
    return json.loads((out / "report.json").read_text())


def maps(out, keys=("normal", "normal_valid", "semantic", "stability")) -> dict:
    dataset = labelgen.open_dataset(out)
    return {name: {key: dataset[name][key] for key in keys} for name in dataset.names}


@pytest.fixture(scope="module")
def first_run(demo_tree, moge_checkpoint, mask2former_checkpoint, tmp_path_factory):
    from .tiny import register_tiny_backbone

    register_tiny_backbone()
    tmp = tmp_path_factory.mktemp("teacher_run")
    path = recipe(tmp, moge_checkpoint[0], mask2former_checkpoint[0])
    out = tmp / "out"
    assert labelgen_run(path, out, demo_tree) == 0
    return tmp, path, out


def test_a_run_computes_the_teachers_into_verified_shards_with_their_provenance(first_run, moge_checkpoint):
    _tmp, _path, out = first_run
    assert verify_dataset(out) == []
    done = report(out)
    assert done["samples_written"] == 6 and done["failures"] == []
    assert done["teachers"] == {"normals": {"computed": 6, "cached": 0, "damaged": 0},
                                "segmentation": {"computed": 6, "cached": 0, "damaged": 0}}
    assert done["timings"]["teacher_s"] > 0
    with h5py.File(next((out / "shards").glob("*.h5"))) as shard:
        provenance = json.loads(shard.attrs["teachers"])
        samples = shard["samples"]
        group = samples[next(iter(samples.keys()))]
        sources = json.loads(group.attrs["sources"])
    from labelgen.files.digest import file_sha256

    assert provenance["normals"]["model"] == "moge"
    assert provenance["normals"]["checkpoint_sha256"] == file_sha256(moge_checkpoint[0])
    assert provenance["segmentation"]["settings"]["overlap_mask_area_threshold"] == 0.0
    assert sources["normals"].startswith("teacher moge") and sources["segmentation"].startswith("teacher mask2former")
    sample = next(iter(maps(out).values()))
    assert sample["normal_valid"].mean() > 0.5 and (sample["semantic"] != 255).any()
    assert (out / "teacher_cache").is_dir()


def test_a_rerun_resumes_and_computes_no_teacher(first_run, demo_tree):
    _tmp, path, out = first_run
    assert labelgen_run(path, out, demo_tree) == 0
    again = report(out)
    assert again["samples_resumed"] == 6 and again["teachers"] == {}


def test_another_spec_reuses_the_cached_teacher_outputs_and_labels_as_a_fresh_forward(first_run, demo_tree,
                                                                                       moge_checkpoint,
                                                                                       mask2former_checkpoint):
    tmp, _path, out = first_run
    other = recipe(tmp, moge_checkpoint[0], mask2former_checkpoint[0], eps=0.3)
    second = tmp / "eps03"
    assert labelgen_run(other, second, demo_tree, "--teacher-cache", str(out / "teacher_cache")) == 0
    assert report(second)["teachers"] == {"normals": {"computed": 0, "cached": 6, "damaged": 0},
                                          "segmentation": {"computed": 0, "cached": 6, "damaged": 0}}
    first, cached = maps(out), maps(second)
    assert list(first) == list(cached)
    for name in first:
        for key in ("normal", "normal_valid", "semantic"):   # bit for bit: the cache form is used on both paths
            np.testing.assert_array_equal(first[name][key], cached[name][key], err_msg=f"{name} {key}")
    assert any((first[n]["stability"] != cached[n]["stability"]).any() for n in first)  # eps did change labels


def test_a_damaged_cache_entry_is_recomputed(first_run, demo_tree, tmp_path):
    _, path, out = first_run
    cache = tmp_path / "cache"
    import shutil

    shutil.copytree(out / "teacher_cache", cache)
    entries = sorted(cache.rglob("*.npz"))
    entries[0].write_bytes(entries[0].read_bytes()[:100])
    assert labelgen_run(path, tmp_path / "out", demo_tree, "--teacher-cache", str(cache)) == 0
    counts = report(tmp_path / "out")["teachers"]
    assert sum(c["damaged"] for c in counts.values()) == 1 and sum(c["computed"] for c in counts.values()) == 1
    assert sum(c["cached"] for c in counts.values()) == 11


def test_another_checkpoint_refuses_resume_naming_its_sha256(first_run, demo_tree, mask2former_checkpoint,
                                                            tmp_path, capsys):
    _, _, out = first_run
    other = tmp_path / "other.pt"
    save_tiny_moge(other, seed=5)
    assert labelgen_run(recipe(tmp_path, other, mask2former_checkpoint[0]), out, demo_tree) == 2
    err = capsys.readouterr().err
    assert "teachers.normals.checkpoint_sha256" in err and err.count("\n") == 1


# --- user teachers (module:factory) -----------------------------------------------------------------------
USER_TEACHERS = '''
import numpy as np

class Planes:
    """Every pixel faces the camera; the image whose top-left pixel is 13 makes the teacher fail."""
    def __init__(self, config, checkpoint, device):
        pass
    def predict(self, images):
        if (images[:, 0, 0, 0] == 13).any():
            raise RuntimeError("this image breaks the teacher")
        return [{"normals": np.tile(np.float32([0, 0, -1]), (*image.shape[:2], 1))} for image in images]

class Halves:
    def __init__(self, config, checkpoint, device):
        pass
    def predict(self, images):
        out = []
        for image in images:
            ids = np.ones(image.shape[:2], np.int32)
            ids[: image.shape[0] // 2] = 2
            out.append({"ids": ids, "names": {1: "road", 2: "sky"}})
        return out

class WrongShape:
    def __init__(self, config, checkpoint, device):
        pass
    def predict(self, images):
        return [{"normals": np.zeros((2, 2, 3), np.float32)} for _ in images]

def not_a_teacher(config, checkpoint, device):
    return object()

class Recording(Planes):
    """Planes, noting the size of each batch it is given; it declares its outputs independent of the batch."""
    batches = []
    batch_invariant = True
    def predict(self, images):
        Recording.batches.append(len(images))
        return super().predict(images)

class OneByOne(Recording):
    batch_invariant = False
'''


@pytest.fixture
def user_teachers(tmp_path, monkeypatch):
    (tmp_path / "user_teachers_mod.py").write_text(USER_TEACHERS)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "user_teachers_mod"
    sys.modules.pop("user_teachers_mod", None)


def raws(values=(0, 0, 0), hw=(8, 10)):
    return [RawSample(name=f"s{k}", image=np.full((*hw, 3), v, np.uint8), depth=np.ones(hw, np.float32),
                      K=np.eye(3), sources={"image": f"/data/s{k}.jpg"}) for k, v in enumerate(values)]


def stage(module, normals=None, segmentation=None, cache=None) -> TeacherStage:
    teachers = []
    if normals:
        teachers.append(resolve_teacher("normals", NormalsTeacherConfig(model=f"{module}:{normals}", batch_size=2),
                                        allow_download=False))
    if segmentation:
        teachers.append(resolve_teacher("segmentation", SegmentationTeacherConfig(model=f"{module}:{segmentation}"),
                                        allow_download=False))
    return TeacherStage(tuple(teachers), None if cache is None else str(cache))


def teach(samples, teacher_stage):
    failures = []
    kept, counts = run_teachers(samples, teacher_stage, "cpu", taxonomy=default_taxonomy(), unknown_class=1,
                                fail=lambda err, raw: failures.append((raw.name, err)))
    return kept, counts, failures


def test_user_teachers_fill_normals_and_classes_through_the_taxonomy(user_teachers, tmp_path):
    kept, report, failures = teach(raws(), stage(user_teachers, "Planes", "Halves", tmp_path))
    assert failures == [] and len(kept) == 3
    np.testing.assert_array_equal(kept[0].normals[0, 0], [0, 0, -1])
    sky, road = default_taxonomy().classify("sky", 1), default_taxonomy().classify("road", 1)
    assert (kept[0].classes[:4] == sky).all() and (kept[0].classes[4:] == road).all()
    assert report.counts["normals"] == {"computed": 3, "cached": 0, "damaged": 0}
    _, again, _ = teach(raws(), stage(user_teachers, "Planes", "Halves", tmp_path))
    assert again.counts["segmentation"] == {"computed": 0, "cached": 3, "damaged": 0}


def test_a_sample_that_breaks_the_teacher_fails_alone(user_teachers):
    kept, _report, failures = teach(raws((0, 13, 0)), stage(user_teachers, "Planes"))
    assert [raw.name for raw in kept] == ["s0", "s2"] and [name for name, _ in failures] == ["s1"]
    assert "breaks the teacher" in str(failures[0][1])


def test_a_teacher_output_of_the_wrong_shape_fails_its_samples_with_a_typed_error(user_teachers):
    kept, _, failures = teach(raws(), stage(user_teachers, "WrongShape"))
    assert kept == [] and len(failures) == 3
    error = failures[0][1]
    assert isinstance(error, ConfigError) and error.kind == "bad_teacher_output"
    assert "not float (8, 10, 3)" in error.message


def test_a_factory_that_gives_no_teacher_or_cannot_be_imported_is_a_teacher_error(user_teachers):
    with pytest.raises(TeacherError, match=r"has no predict\(images\) method"):
        teach(raws((0,)), stage(user_teachers, "not_a_teacher"))
    with pytest.raises(TeacherError, match="cannot be imported"):
        teach(raws((0,)), stage("no_such_module_xyz", "Planes"))


def test_a_missing_package_is_a_teacher_error_with_the_install_line_and_is_not_retried(user_teachers, tmp_path,
                                                                                       monkeypatch):
    (tmp_path / "needs_absent_mod.py").write_text(
        "calls = []\ndef Teacher(config, checkpoint, device):\n    calls.append(1)\n    import absent_package_xyz\n")
    for _ in range(2):
        with pytest.raises(TeacherError) as error:
            teach(raws((0, 0, 0)), stage("needs_absent_mod", "Teacher"))
        assert "labelgen[teachers]" in error.value.hint
    assert sys.modules["needs_absent_mod"].calls == [1]   # loaded once: the error is kept, not retried per batch
    sys.modules.pop("needs_absent_mod")


def test_rerunning_into_the_same_folder_with_another_spec_and_overwrite_keeps_the_cache(first_run, demo_tree,
                                                                                        moge_checkpoint,
                                                                                        mask2former_checkpoint,
                                                                                        tmp_path):
    import shutil

    out = first_run[2]
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    other = recipe(tmp_path, moge_checkpoint[0], mask2former_checkpoint[0], eps=0.25)
    assert labelgen_run(other, copy, demo_tree, "--overwrite") == 0
    assert {role: c["computed"] for role, c in report(copy)["teachers"].items()} == {"normals": 0, "segmentation": 0}


@pytest.mark.parametrize("teacher, calls", [("Recording", [2, 4]), ("OneByOne", [1] * 6)])
def test_a_shard_is_not_split_into_parts_smaller_than_the_teacher_s_batch(user_teachers, demo_tree, tmp_path,
                                                                         teacher, calls):
    """2 worker threads, shards of 4: the run would label each shard in 2 parts of 2; a teacher batch of 4
    keeps the 4 together (the shard of the 2 samples left is one batch of 2). predict() gets the whole batch
    only from a teacher that declares batch_invariant; any other, one image per call."""
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump({
        "input": {"kind": "manifest"}, "output": {"shard_size": 4}, "keypoints": {"enabled": False},
        "teachers": {"normals": {"model": f"{user_teachers}:{teacher}", "batch_size": 4}},
        "engine": {"scheduler": "threads", "workers": 2}}))
    assert labelgen_run(path, tmp_path / "out", demo_tree) == 0
    assert sorted(sys.modules[user_teachers].Recording.batches) == calls


def test_the_teachers_recipe_labels_a_tree_whose_scene_info_are_loftrs_pickled_dicts(demo_copy, moge_checkpoint,
                                                                                      mask2former_checkpoint,
                                                                                      tmp_path):
    from labelgen.testing.loftr_files import pickle_scene_infos

    root, _ = demo_copy
    pickle_scene_infos(root / "scene_info_0.1_0.7")
    out = tmp_path / "out"
    settings = ["input.trust_pickle=true", "input.exclude_test=false", "keypoints.enabled=false",
                f"teachers.normals.checkpoint={moge_checkpoint[0]}", "teachers.normals.num_tokens=64",
                "teachers.normals.precision=fp32", f"teachers.segmentation.checkpoint={mask2former_checkpoint[0]}",
                "teachers.segmentation.precision=fp32", "engine.batch_size=2"]
    recipe_path = Path(__file__).resolve().parents[2] / "pipelines" / "megadepth_teachers.yaml"
    assert main(["run", str(recipe_path), "--root", str(root), "--out", str(out), "--scheduler", "threads",
                 "--workers", "1", "--no-progress", *[arg for key in settings for arg in ("--set", key)]]) == 0
    assert verify_dataset(out) == [] and report(out)["samples_written"] == 6
