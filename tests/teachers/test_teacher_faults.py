"""`labelgen run` with teachers whose checkpoint, cache or folder is not what it claims to be (issue 29): a
checkpoint that does not load or changed since the run hashed it stops the run with one line, once; a cache
entry is used only for the key it was written for and only when whole, else counted, recomputed and named;
a bad --teacher-cache is named as such; the outputs do not depend on the teachers' batch size."""
import errno
import json
import shutil
import struct
import sys
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import yaml

from labelgen.errors import TeacherError
from labelgen.teachers.registry import loaded_teacher, resolve_teacher
from labelgen.teachers.teacher_section import NormalsTeacherConfig

from .test_stage import labelgen_run, maps, report
from .tiny import save_tiny_moge, tiny_moge_config

USER_TEACHERS = '''
from pathlib import Path
import numpy as np

class ByImage:
    """Normals that differ from image to image (their direction follows the mean pixel)."""
    def __init__(self, config, checkpoint, device):
        pass
    def predict(self, images):
        out = []
        for image in images:
            direction = np.float32([image.mean() / 255.0 - 0.5, 0.25, -1.0])
            out.append({"normals": np.tile(direction / np.linalg.norm(direction), (*image.shape[:2], 1))})
        return out

class Replacing(ByImage):
    """A load during which the checkpoint file is replaced by another."""
    def __init__(self, config, checkpoint, device):
        Path(checkpoint).write_bytes(b"other weights")
'''


@pytest.fixture
def user_teachers(tmp_path, monkeypatch):
    from labelgen.teachers.registry import _load_once

    _load_once.cache_clear()
    (tmp_path / "fault_teachers_mod.py").write_text(USER_TEACHERS)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "fault_teachers_mod"
    sys.modules.pop("fault_teachers_mod", None)


def write_recipe(path: Path, teachers: dict, **engine) -> Path:
    path.write_text(yaml.safe_dump({
        "input": {"kind": "manifest"}, "output": {"shard_size": 2}, "keypoints": {"enabled": False},
        "teachers": teachers, "engine": {"scheduler": "threads", "workers": 1, **engine}}))
    return path


def one_error_line(capfd) -> str:
    """The run's stderr, which must be one line (no traceback, no library report)."""
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("labelgen run: error: "), err
    return lines[0]


# --- checkpoints that cannot be used: one line, once, no traceback -------------------------------------------
def moge_weights_of_another_config(path: Path) -> Path:
    """A MoGe-2 model.pt whose weights do not fit its own model_config (the scale head's width differs)."""
    source = path.with_name("source.pt")
    save_tiny_moge(source)
    saved = torch.load(source, weights_only=True)
    saved["model_config"] = {**tiny_moge_config(), "scale_head": {"dims": [64, 16, 1]}}
    torch.save(saved, path)
    return path


def mask2former_of_another_architecture(folder: Path, checkpoint: Path) -> Path:
    shutil.copytree(checkpoint, folder)
    config = json.loads((folder / "config.json").read_text())
    config["num_queries"] = 6
    (folder / "config.json").write_text(json.dumps(config))
    return folder


@pytest.mark.parametrize("case", ["garbage moge", "moge of another config", "mask2former of another architecture"])
def test_a_checkpoint_that_does_not_load_stops_the_run_with_one_line(case, demo_tree, tmp_path, capfd,
                                                                    mask2former_checkpoint):
    if case == "garbage moge":
        (tmp_path / "model.pt").write_bytes(b"garbage" * 100)
        teachers = {"normals": {"model": "moge", "checkpoint": str(tmp_path / "model.pt"), "num_tokens": 64}}
        words = ["teachers.normals", "not a MoGe-2 checkpoint", "torch.load reads no weights"]
    elif case == "moge of another config":
        path = moge_weights_of_another_config(tmp_path / "model.pt")
        teachers = {"normals": {"model": "moge", "checkpoint": str(path), "num_tokens": 64}}
        words = ["teachers.normals", "3 mismatched (another shape) key(s): scale_head.0.weight"]
    else:
        folder = mask2former_of_another_architecture(tmp_path / "m2f", mask2former_checkpoint[0])
        teachers = {"segmentation": {"model": "mask2former", "checkpoint": str(folder)}}
        words = ["teachers.segmentation", "mismatched (another shape) key(s): model.transformer_module.queries"]
    capfd.readouterr()
    assert labelgen_run(write_recipe(tmp_path / "recipe.yaml", teachers), tmp_path / "out", demo_tree) == 2
    captured = capfd.readouterr()
    lines = [line for line in captured.out.splitlines() + captured.err.splitlines() if line.strip()]
    assert [line for line in lines if "labelgen run: error:" in line] == [lines[-1]], lines
    assert "LOAD REPORT" not in captured.out + captured.err and "Traceback" not in captured.out + captured.err
    for word in words:
        assert word in lines[-1], lines[-1]
    assert len(lines) == 2 and lines[0].startswith("labelgen run: starting"), lines   # no line per sample
    assert not list((tmp_path / "out" / "shards").glob("*.h5"))


def test_a_checkpoint_replaced_after_the_run_hashed_it_is_refused_by_the_worker(user_teachers, demo_tree, tmp_path,
                                                                                capfd):
    checkpoint = tmp_path / "weights.bin"
    checkpoint.write_bytes(b"the run's weights")
    teachers = {"normals": {"model": f"{user_teachers}:Replacing", "checkpoint": str(checkpoint)}}
    capfd.readouterr()
    assert labelgen_run(write_recipe(tmp_path / "recipe.yaml", teachers), tmp_path / "out", demo_tree) == 2
    line = capfd.readouterr().err.strip()
    assert "\n" not in line and "teachers.normals.checkpoint changed since the run started" in line
    import hashlib

    assert hashlib.sha256(b"other weights").hexdigest() in line and hashlib.sha256(b"the run's weights").hexdigest() in line
    assert not list((tmp_path / "out" / "shards").glob("*.h5")) and not list(tmp_path.rglob("*.npz"))


def test_a_moge_checkpoint_replaced_in_place_is_not_loaded_under_the_old_sha256(moge_checkpoint, tmp_path):
    path = tmp_path / "model.pt"
    shutil.copy(moge_checkpoint[0], path)
    teacher = resolve_teacher("normals", NormalsTeacherConfig(model="moge", checkpoint=str(path), num_tokens=64),
                              allow_download=False)
    save_tiny_moge(path, seed=5)   # another model where the run's was
    with pytest.raises(TeacherError) as error:
        loaded_teacher(teacher, "cpu")
    assert error.value.kind == "checkpoint_changed" and teacher.checkpoint_sha256 in error.value.message


# --- the teacher cache ---------------------------------------------------------------------------------------
def first_run_with_cache(user_teachers, demo_tree, tmp_path) -> tuple[Path, Path, dict]:
    """(recipe, cache, normals by sample) of a run of ByImage filling a teacher cache."""
    recipe = write_recipe(tmp_path / "recipe.yaml", {"normals": {"model": f"{user_teachers}:ByImage"}})
    cache = tmp_path / "cache"
    assert labelgen_run(recipe, tmp_path / "first", demo_tree, "--teacher-cache", str(cache)) == 0
    return recipe, cache, maps(tmp_path / "first", ("normal",))


def test_a_cache_entry_copied_over_another_is_misfiled_recomputed_and_named(user_teachers, demo_tree, tmp_path):
    recipe, cache, first = first_run_with_cache(user_teachers, demo_tree, tmp_path)
    a, b = sorted(cache.rglob("*.npz"))[:2]
    shutil.copy(a, b)   # `cp A.npz B.npz`: B's image would get A's normals
    assert labelgen_run(recipe, tmp_path / "second", demo_tree, "--teacher-cache", str(cache)) == 0
    counts = report(tmp_path / "second")["teachers"]["normals"]
    assert {k: counts[k] for k in ("computed", "cached", "damaged", "misfiled")} == \
        {"computed": 1, "cached": 5, "damaged": 0, "misfiled": 1}
    [named] = counts["entries_redone"]
    assert named["path"] == str(b) and named["problem"].startswith("misfiled: was written for ")
    second = maps(tmp_path / "second", ("normal",))
    for name in first:
        np.testing.assert_array_equal(first[name]["normal"], second[name]["normal"], err_msg=name)


def zlib_damage(path: Path) -> None:
    """Make the first stored (deflated) member's data an invalid deflate block: reading it is a zlib.error."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.infolist()[0]
    name_length, extra_length = struct.unpack("<HH", data[info.header_offset + 26:info.header_offset + 30])
    data[info.header_offset + 30 + name_length + extra_length] = 0xFF   # BTYPE 11: "invalid block type"
    path.write_bytes(bytes(data))


def test_a_cache_entry_whose_decompression_fails_is_recomputed_and_named(user_teachers, demo_tree, tmp_path):
    recipe, cache, first = first_run_with_cache(user_teachers, demo_tree, tmp_path)
    damaged = min(cache.rglob("*.npz"))
    zlib_damage(damaged)
    assert labelgen_run(recipe, tmp_path / "second", demo_tree, "--teacher-cache", str(cache)) == 0
    second = maps(tmp_path / "second", ("normal",))
    for name in first:
        np.testing.assert_array_equal(first[name]["normal"], second[name]["normal"], err_msg=name)
    done = report(tmp_path / "second")
    assert done["failures"] == [] and done["samples_written"] == 6
    counts = done["teachers"]["normals"]
    assert (counts["computed"], counts["cached"], counts["damaged"]) == (1, 5, 1)
    [named] = counts["entries_redone"]
    assert named["path"] == str(damaged) and "error" in named["problem"] and named["problem"].startswith("damaged")
    assert labelgen_run(recipe, tmp_path / "third", demo_tree, "--teacher-cache", str(cache)) == 0
    assert report(tmp_path / "third")["teachers"]["normals"] == {"computed": 0, "cached": 6, "damaged": 0}


@pytest.mark.parametrize("default", [False, True])
def test_a_teacher_cache_that_is_a_file_is_named_before_any_worker_starts(user_teachers, demo_tree, tmp_path,
                                                                          capfd, default):
    recipe = write_recipe(tmp_path / "recipe.yaml", {"normals": {"model": f"{user_teachers}:ByImage"}})
    cache = tmp_path / "out" / "teacher_cache" if default else tmp_path / "cache"
    cache.parent.mkdir(exist_ok=True)
    cache.write_text("not a folder")
    capfd.readouterr()
    flags = () if default else ("--teacher-cache", str(cache))
    assert labelgen_run(recipe, tmp_path / "out", demo_tree, *flags) == 2
    line = one_error_line(capfd)
    assert "the teacher cache" in line and str(cache) in line and "--teacher-cache" in line
    assert "--out" not in line and not list((tmp_path / "out" / "shards").glob("*"))


@pytest.mark.parametrize("code, words", [(errno.ENOSPC, "free space on the disk holding {cache}, then rerun"),
                                         (errno.EROFS, "make {cache} writable, or choose another --teacher-cache")])
def test_a_teacher_cache_that_cannot_be_written_mid_run_stops_it_naming_the_cache(user_teachers, demo_tree, tmp_path,
                                                                                  capfd, monkeypatch, code, words):
    from labelgen.teachers import cache as cache_module

    def refused(path, data):
        raise OSError(code, "refused", str(path))

    monkeypatch.setattr(cache_module, "atomic_write", refused)
    recipe = write_recipe(tmp_path / "recipe.yaml", {"normals": {"model": f"{user_teachers}:ByImage"}})
    cache = tmp_path / "cache"
    capfd.readouterr()
    assert labelgen_run(recipe, tmp_path / "out", demo_tree, "--teacher-cache", str(cache)) == 2
    line = one_error_line(capfd)
    assert "cannot write the teacher cache while writing a teacher's outputs into it: refused" in line
    assert words.format(cache=cache) in line, line
    assert "output folder" not in line and str(tmp_path / "out") not in line


# --- batch size ----------------------------------------------------------------------------------------------
def stored_bytes(out: Path) -> dict:
    """Every sample dataset of every shard of a run, as bytes, by shard, sample and dataset."""
    found = {}
    for shard in sorted((out / "shards").glob("*.h5")):
        with h5py.File(shard) as h5:
            def visit(name, item, shard=shard.name):
                if isinstance(item, h5py.Dataset):
                    found[f"{shard}/{name}"] = item[()].tobytes()
            h5["samples"].visititems(visit)
    return found


def test_the_teachers_outputs_do_not_depend_on_their_batch_size(demo_tree, moge_checkpoint, mask2former_checkpoint,
                                                                tmp_path):
    """MoGe-2 and Mask2Former (tiny, random weights) with batch_size 1 and 4: byte-equal shards."""
    runs = {}
    for batch in (1, 4):
        teachers = {"normals": {"model": "moge", "checkpoint": str(moge_checkpoint[0]), "num_tokens": 64,
                                "batch_size": batch},
                    "segmentation": {"model": "mask2former", "checkpoint": str(mask2former_checkpoint[0]),
                                     "batch_size": batch, "threshold": 0.5, "overlap_mask_area_threshold": 0.0}}
        recipe = write_recipe(tmp_path / f"batch{batch}.yaml", teachers)
        recipe.write_text(recipe.read_text().replace("shard_size: 2", "shard_size: 6"))
        assert labelgen_run(recipe, tmp_path / f"out{batch}", demo_tree) == 0
        assert report(tmp_path / f"out{batch}")["teachers"]["normals"]["computed"] == 6
        runs[batch] = stored_bytes(tmp_path / f"out{batch}")
    assert sorted(runs[1]) == sorted(runs[4]) and any("normal" in key for key in runs[1])
    differing = [key for key in runs[1] if runs[1][key] != runs[4][key]]
    assert differing == []
