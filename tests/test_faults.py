"""The fault corpus: bad inputs and hostile environments, each put through the `labelgen` command on a tiny
dataset built here, with the outcome it must have (issue 11). A fault in one sample fails that sample and the
run goes on; a fault in the command's own inputs is one line `labelgen CMD: error: ...` naming the file or key,
never a traceback or a hang.

    python -m pytest tests/test_faults.py      # as tests
    python -m tests.test_faults                # the table of cases and outcomes
"""
from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from unittest import mock

import cv2
import h5py
import numpy as np
import pytest

from labelgen.train.log import RowLog

from .faultdata import bomb_png, deep_json, exr_header_only, fifo, h5_with_missing_filter, npy_header_only

REPO = Path(__file__).resolve().parents[1]
FOLDER_RECIPE = REPO / "pipelines" / "folder.yaml"
HW = (32, 48)
K = [[40.0, 0.0, 24.0], [0.0, 40.0, 16.0], [0.0, 0.0, 1.0]]
BOMB_HW = (10000, 10000)        # 100 MP > the 64 MP default; a 12 kB PNG that decodes to 300 MB
FAST = ["--scheduler", "threads", "--workers", "1", "--no-progress", "--set", "keypoints.enabled=false"]
TIMEOUT_S = 120                 # a case that hangs (a FIFO read) fails instead of blocking the suite


@dataclass
class Outcome:
    """What one command did: exit code, everything written to fd 1 and 2 (Python and C libraries)."""

    code: int
    stdout: str
    stderr: str
    out: Path

    def error_line(self) -> str:
        """The single `labelgen CMD: error:` line of a refused command, with no traceback around it."""
        assert "Traceback" not in self.stderr, self.stderr
        lines = [line for line in self.stderr.splitlines() if line.startswith("labelgen ") and ": error: " in line]
        assert self.code == 2 and len(lines) == 1, (self.code, self.stderr)
        return lines[0]

    @property
    def report(self) -> dict:
        return json.loads((self.out / "report.json").read_text())

    def left_out(self, name: str) -> dict:
        """The index problem of sample `name`."""
        found = [p for p in self.report["index_problems"] if p.get("name") == name]
        assert len(found) == 1, self.report["index_problems"]
        return found[0]

    def failure(self, name: str) -> dict:
        found = [f for f in self.report["failures"] if f.get("name") == name]
        assert len(found) == 1, self.report["failures"]
        return found[0]

    def labelled(self) -> list[str]:
        import labelgen

        assert self.code == 0, self.stderr
        return list(labelgen.open_dataset(self.out).names)


@contextlib.contextmanager
def _captured():
    """Redirect fd 1 and 2 (and sys.stdout / sys.stderr) into temp files; yields a dict filled on exit."""
    texts: dict[int, str] = {}
    with contextlib.ExitStack() as stack:
        files = {fd: stack.enter_context(tempfile.TemporaryFile(mode="w+")) for fd in (1, 2)}
        saved = {fd: os.dup(fd) for fd in files}
        sys.stdout.flush()
        sys.stderr.flush()
        try:
            for fd, handle in files.items():
                os.dup2(handle.fileno(), fd)
            with contextlib.redirect_stdout(files[1]), contextlib.redirect_stderr(files[2]):
                yield texts
        finally:
            for fd, handle in files.items():
                handle.flush()
                os.dup2(saved[fd], fd)
                os.close(saved[fd])
                handle.seek(0)
                texts[fd] = handle.read()


def _timeout(signum, frame):
    raise TimeoutError(f"the command did not finish within {TIMEOUT_S} s")


def cli(*argv, out: Path | None = None) -> Outcome:
    """Run `labelgen ARGV` in this process."""
    from labelgen.cli import main

    previous = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(TIMEOUT_S)
    try:
        with _captured() as texts:
            code = main([str(a) for a in argv])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return Outcome(code, texts[1], texts[2], out)


class Tiny:
    """A folder-layout dataset under base/data: images a, b (32 x 48 JPEG), depth/*.npy (2 m everywhere),
    cameras.json with K and identity poses, pairs.txt "a b 0.5"; runs write base/out."""

    def __init__(self, base: Path):
        self.base, self.root, self.out = base, base / "data", base / "out"
        for k, stem in enumerate("ab"):
            self.image(stem, seed=k)
            self.depth(stem, np.full(HW, 2.0, np.float32))
        self.cameras({stem: {"K": K, "pose": np.eye(4).tolist()} for stem in "ab"})
        (self.root / "pairs.txt").write_text("a b 0.5\n")

    def image(self, stem: str, seed: int = 0) -> Path:
        path = self.root / "images" / f"{stem}.jpg"
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), np.random.default_rng(seed).integers(0, 256, (*HW, 3), dtype=np.uint8))
        return path

    def depth(self, stem: str, array: np.ndarray) -> Path:
        path = self.root / "depth" / f"{stem}.npy"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, array)
        return path

    def cameras(self, cameras: dict) -> None:
        (self.root / "cameras.json").write_text(json.dumps(cameras))

    def record(self, stem: str, **changes) -> dict:
        return {"name": stem, "image": f"images/{stem}.jpg", "depth": f"depth/{stem}.npy", "depth_format": "npy",
                "K": K, "pose": np.eye(4).tolist(), **changes}

    def manifest(self, *records: dict) -> Path:
        path = self.base / "manifest.jsonl"
        path.write_text("".join(json.dumps(r) + "\n" for r in records))
        return path

    def run(self, *extra, out: Path | None = None) -> Outcome:
        out = out or self.out
        return cli("run", FOLDER_RECIPE, "--root", self.root, "--out", out, *FAST, *extra, out=out)

    def run_manifest(self, *records: dict, extra=()) -> Outcome:
        return self.run("--manifest", self.manifest(*records), *extra)


# ---------------------------------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    name: str
    item: str            # issue 11 item
    fault: str
    check: Callable[[Tiny], str]   # builds the fault, runs, asserts; returns the outcome in words


CASES: list[Case] = []


def case(item: str, fault: str):
    def register(check):
        CASES.append(Case(check.__name__, item, fault, check))
        return check
    return register


def _not_retried(data: Tiny, rerun: Callable[[], Outcome]) -> str:
    """The failures recorded are input errors: the shard's marker asks for no retry, and a rerun leaves it."""
    marker = json.loads((data.out / "shards" / "shard-00000.json").read_text())
    before = (data.out / "shards" / "shard-00000.h5").stat().st_mtime_ns
    assert marker["retry"] is False and rerun().code in (0, 1)
    assert (data.out / "shards" / "shard-00000.h5").stat().st_mtime_ns == before
    return "a rerun keeps the shard (not retried)"


@case("3", "a 12 kB 1-bit PNG of 10000 x 10000 pixels in images/")
def pixel_bomb_image(data):
    (data.root / "images" / "a.jpg").unlink()
    bomb_png(data.root / "images" / "a.png", BOMB_HW)
    result = data.run()
    assert result.labelled() == ["b"] and result.left_out("a")["kind"] == "too_many_pixels"
    return "a left out at indexing [too_many_pixels], b labelled"


@case("3", "the same PNG named by a manifest (no index-time check)")
def pixel_bomb_image_in_manifest(data):
    bomb_png(data.root / "images" / "bomb.png", BOMB_HW)
    records = data.record("a", image="images/bomb.png"), data.record("b")
    result = data.run_manifest(*records)
    assert result.labelled() == ["b"] and result.failure("a")["kind"] == "too_many_pixels"
    return f"a fails at load [too_many_pixels], b labelled; {_not_retried(data, lambda: data.run_manifest(*records))}"


@case("3", "depth .npy, .npz and .h5 whose headers claim 30000 x 30000")
def pixel_bomb_depth(data):
    npy_header_only(data.root / "depth" / "a.npy", (30000, 30000))
    (data.root / "depth" / "b.npy").unlink()
    npy_header_only(data.root / "depth" / "b.npz", (30000, 30000))
    data.image("c")
    with h5py.File(data.root / "depth" / "c.h5", "w") as handle:  # chunked, never written: a few kB
        handle.create_dataset("depth", shape=(30000, 30000), dtype=np.float32, chunks=(256, 256))
    result = data.run()
    kinds = {name: result.left_out(name)["kind"] for name in "abc"}
    assert result.code == 1 and set(kinds.values()) == {"too_many_pixels"}, kinds
    return "all three left out at indexing [too_many_pixels]; exit 1 (nothing to label)"


@case("3", "EXR depth and 16-bit PNG depth with huge headers, via a manifest")
def pixel_bomb_exr_png16(data):
    exr_header_only(data.root / "depth" / "a.exr", (20000, 30000))
    bomb_png(data.root / "depth" / "b.png", BOMB_HW)
    result = data.run_manifest(data.record("a", depth="depth/a.exr", depth_format="exr"),
                               data.record("b", depth="depth/b.png", depth_format="png16"))
    assert {result.failure(n)["kind"] for n in "ab"} == {"too_many_pixels"}
    return "both fail at load [too_many_pixels]"


@case("3", "a segmentation PNG of 10000 x 10000 pixels")
def pixel_bomb_segmentation(data):
    bomb_png(data.root / "segmentation" / "a.png", BOMB_HW)
    (data.root / "segmentation" / "panoptic.json").write_text(json.dumps({"annotations": [], "categories": []}))
    result = data.run()
    assert result.labelled() == ["b"] and result.left_out("a")["kind"] == "too_many_pixels"
    return "a left out at indexing [too_many_pixels], b labelled"


@case("3", "input.max_pixels is configurable: 1000 refuses the 32 x 48 images")
def pixel_limit_configurable(data):
    result = data.run("--set", "input.max_pixels=1000")
    assert result.code == 1 and result.left_out("a")["kind"] == "too_many_pixels"
    return "both left out [too_many_pixels]; exit 1"


@case("4", "a symlink under images/ to an image outside the data root; then input.allow_outside_root=true")
def symlink_outside_root(data):
    outside = data.base / "elsewhere" / "c.jpg"
    outside.parent.mkdir()
    cv2.imwrite(str(outside), np.zeros((*HW, 3), np.uint8))
    (data.root / "images" / "c.jpg").symlink_to(outside)
    data.cameras({stem: {"K": K, "pose": np.eye(4).tolist()} for stem in "abc"})
    data.depth("c", np.full(HW, 2.0, np.float32))
    refused = data.run()
    assert refused.labelled() == ["a", "b"] and refused.left_out("c")["kind"] == "outside_root"
    allowed = data.run("--set", "input.allow_outside_root=true", "--overwrite")
    assert allowed.labelled() == ["a", "b", "c"]
    return "c left out [outside_root]; with the opt-in all three labelled"


@case("4", "manifest paths that are absolute or escape with ..")
def manifest_paths_outside_root(data):
    outside = data.base / "secret.npy"
    np.save(outside, np.full(HW, 2.0, np.float32))
    result = data.run_manifest(data.record("a", depth=str(outside)), data.record("b", depth="../secret.npy"))
    assert result.code == 1 and {result.failure(n)["kind"] for n in "ab"} == {"outside_root"}
    return "both fail [outside_root]; exit 1"


@case("5", "relative --out with workers whose working directory is another folder")
def relative_out_external_workers(data):
    from distributed import LocalCluster

    elsewhere = data.base / "worker_cwd"
    elsewhere.mkdir()
    here = os.getcwd()
    os.chdir(elsewhere)
    try:
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None)
    finally:
        os.chdir(here)
    with cluster, contextlib.chdir(data.base):
        result = cli("run", FOLDER_RECIPE, "--root", data.root, "--out", "out", *FAST, "--scheduler",
                     cluster.scheduler_address, out=data.out)
    assert result.labelled() == ["a", "b"] and not (elsewhere / "out").exists()
    verified = cli("verify", data.out)
    assert verified.code == 0, verified.stdout
    return "shards written under the absolute OUT; verify OK"


@case("5", "a worker reports a shard that is not where the index would say")
def finalize_checks_shards(data):
    from labelgen.engine import run as run_module

    def then_lose(real):
        def write_then_lose(task, *args):
            marker = real(task, *args)
            (Path(task.out_dir) / marker.file).unlink()
            return marker
        return write_then_lose

    # a shard's marker comes from pack_shard, or from merge_parts when its parts ran on several workers
    with mock.patch.object(run_module, "pack_shard", then_lose(run_module.pack_shard)), \
            mock.patch.object(run_module, "merge_parts", then_lose(run_module.merge_parts)):
        result = data.run()
    assert result.code == 1 and not (data.out / "index.json").exists()
    assert [f["kind"] for f in result.report["failures"]] == ["shard_missing"]
    return "exit 1, no index.json, failure [shard_missing] naming the path"


@case("6", "a FIFO named images/c.jpg, and one named cameras.json")
def fifo_inputs(data):
    fifo(data.root / "images" / "c.jpg")
    result = data.run()
    assert result.labelled() == ["a", "b"] and result.left_out("c")["kind"] == "not_a_file"
    (data.root / "cameras.json").unlink()
    fifo(data.root / "cameras.json")
    line = data.run("--overwrite").error_line()
    assert "cameras.json" in line and "FIFO" in line
    return "c left out [not_a_file]; a FIFO cameras.json: one line naming it"


@case("7", "a zero-byte depth .npy, found by indexing and named by a manifest")
def zero_byte_depth(data):
    (data.root / "depth" / "a.npy").write_bytes(b"")
    indexed = data.run()
    assert indexed.labelled() == ["b"] and indexed.left_out("a")["kind"] == "unreadable_depth"
    loaded = data.run_manifest(data.record("a"), data.record("b"), extra=["--overwrite"])
    assert loaded.labelled() == ["b"] and loaded.failure("a")["kind"] == "unreadable_depth"
    return "a left out / fails [unreadable_depth], b labelled"


@case("7", "a depth .h5 compressed with an HDF5 filter this installation lacks")
def h5_filter_missing(data):
    (data.root / "depth" / "a.npy").unlink()
    h5_with_missing_filter(data.root / "depth" / "a.h5", np.full(HW, 2.0, np.float32))
    result = data.run()
    failure = result.failure("a")
    assert result.labelled() == ["b"] and failure["kind"] == "missing_codec" and "hdf5plugin" in failure["hint"]
    assert json.loads((data.out / "shards" / "shard-00000.json").read_text())["retry"] is True
    return "a fails [missing_codec: install hdf5plugin], b labelled; the shard is redone by a rerun"


@case("8", "cameras.json nested 200k levels deep")
def deep_cameras_json(data):
    (data.root / "cameras.json").write_text(deep_json(200_000))
    line = data.run().error_line()
    assert "cameras.json" in line and "nested too deeply" in line
    return "one line naming cameras.json"


@case("8", "a panoptic JSON nested 100k levels deep")
def deep_panoptic_json(data):
    for stem in "ab":
        cv2.imwrite(_mkdir_then(data.root / "segmentation" / f"{stem}.png"), np.zeros((*HW, 3), np.uint8))
    json_path = data.root / "segmentation" / "panoptic.json"
    json_path.write_text(deep_json(100_000))
    result = data.run()
    failure = result.failure("a")
    assert result.code == 1 and failure["kind"] == "bad_segmentation_json" and failure["path"] == str(json_path)
    assert "nested too deeply" in failure["message"]
    return f"each sample fails [bad_segmentation_json] against the JSON; {_not_retried(data, data.run)}"


def _mkdir_then(path: Path) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    return str(path)


@case("9", "--set 'output.long_side=[' (YAML cannot parse it)")
def bad_set_yaml(data):
    line = data.run("--set", "output.long_side=[").error_line()
    assert "output.long_side" in line
    return "one line naming output.long_side"


@case("10", "a read-only output folder")
def read_only_out(data):
    data.out.mkdir()
    real_open = open

    def refuse(file, mode="r", *args, **kwargs):  # root ignores permission bits, so refuse like a read-only fs
        if str(file).startswith(str(data.out)) and any(c in mode for c in "wax+"):
            raise PermissionError(errno.EROFS, "Read-only file system", str(file))
        return real_open(file, mode, *args, **kwargs)

    os.chmod(data.out, 0o555)
    try:
        with mock.patch("builtins.open", refuse):
            line = data.run().error_line()
    finally:
        os.chmod(data.out, 0o755)
    assert ".lock" in line and "writable" in line
    return "one line naming OUT/.lock, hint: make OUT writable"


@case("11", "the disk is full at start-up (ENOSPC writing run.json)")
def disk_full_at_start(data):
    full = OSError(errno.ENOSPC, "No space left on device")
    with mock.patch("os.fsync", side_effect=full):
        line = data.run().error_line()
    assert "No space left" in line and str(data.out) in line
    assert not list(data.out.glob("*.tmp-*")), list(data.out.iterdir())
    assert data.run().labelled() == ["a", "b"]
    return "one line naming OUT, no run.json.tmp-* left; a rerun passes"


@case("12", "a corrupt OUT/run.json, without and with --overwrite")
def corrupt_run_json(data):
    assert data.run().code == 0
    (data.out / "run.json").write_text("{not json")
    line = data.run().error_line()
    assert "run.json" in line and "--overwrite" in line
    assert data.run("--overwrite").labelled() == ["a", "b"]
    return "one line naming run.json; --overwrite replaces the outputs"


@case("14", "a sample dropped at index time shows in the summary and in inspect")
def dropped_samples_counted(data):
    (data.root / "depth" / "b.npy").unlink()
    result = data.run()
    assert "1/2 samples" in result.stdout and "1 failure(s) (1 left out at indexing)" in result.stdout
    inspected = cli("inspect", data.out)
    assert "1 left out at indexing" in inspected.stdout and "missing_depth" in inspected.stdout
    return "'1/2 samples ... 1 failure(s) (1 left out at indexing)'; inspect lists it"


@case("general", "an empty manifest")
def empty_manifest(data):
    manifest = data.manifest()
    result = data.run("--manifest", manifest)
    assert result.code == 1 and f"no sample to label: {manifest} names none" in result.stderr
    return "exit 1, one line: the manifest names no sample"


@case("15", "one cameras.json entry without K")
def camera_without_K(data):
    data.cameras({"a": {"K": K}, "b": {"pose": np.eye(4).tolist()}})
    result = data.run()
    problem = result.left_out("b")
    assert result.labelled() == ["a"] and problem["kind"] == "no_intrinsics" and "b" in problem["message"]
    return "b left out [no_intrinsics] naming b, a labelled"


@case("16", "depth saved as (1, 1, H, W)")
def depth_with_leading_axes(data):
    data.depth("a", np.full((1, 1, *HW), 2.0, np.float32))
    result = data.run()
    assert result.labelled() == ["a", "b"]
    return "accepted as H x W, both labelled"


@case("17", "complex-valued depth")
def complex_depth(data):
    data.depth("a", np.full(HW, 2.0 + 1.0j, np.complex64))
    result = data.run()
    problem = result.left_out("a")
    assert result.labelled() == ["b"] and problem["kind"] == "bad_shape" and "complex" in problem["message"]
    return "a left out [bad_shape: real numbers], b labelled"


@case("18", "one bad category_id in a panoptic JSON")
def bad_category_id(data):
    for stem in "ab":
        cv2.imwrite(_mkdir_then(data.root / "segmentation" / f"{stem}.png"), np.zeros((*HW, 3), np.uint8))
    (data.root / "segmentation" / "panoptic.json").write_text(json.dumps({
        "categories": [{"id": 1, "name": "building"}],
        "annotations": [{"file_name": "a.png", "segments_info": [{"id": 5, "category_id": "tree?"}]},
                        {"file_name": "b.png", "segments_info": []}]}))
    result = data.run()
    failure = result.failure("a")
    assert result.labelled() == ["b"] and failure["kind"] == "bad_segmentation_json"
    assert "annotations[0].segments_info[0]" in failure["message"]
    return "only a fails, the message names annotations[0].segments_info[0]"


@case("19", "--shard-size 0")
def shard_size_zero(data):
    line = data.run("--shard-size", "0").error_line()
    assert "output.shard_size must be >= 1" in line
    return "one line: output.shard_size must be >= 1"


@case("20", "pair overlaps NaN, negative and above 1 in pairs.txt")
def bad_overlaps(data):
    data.image("c")
    data.depth("c", np.full(HW, 2.0, np.float32))
    data.cameras({stem: {"K": K, "pose": np.eye(4).tolist()} for stem in "abc"})
    (data.root / "pairs.txt").write_text("a b nan\nb c -0.5\na c 1.5\n")
    result = data.run()
    with np.load(data.out / "pairs.npz") as pairs:
        assert len(pairs["overlap"]) == 0
    assert [p["kind"] for p in result.report["index_problems"]] == ["bad_pair"] * 3
    return "no pair stored; three [bad_pair] index problems"


@case("21", 'pairs.txt names with spaces, in double quotes')
def quoted_pair_names(data):
    os.rename(data.root / "images" / "b.jpg", data.root / "images" / "my b.jpg")
    os.rename(data.root / "depth" / "b.npy", data.root / "depth" / "my b.npy")
    data.cameras({stem: {"K": K, "pose": np.eye(4).tolist()} for stem in ("a", "my b")})
    (data.root / "pairs.txt").write_text('a "my b" 0.5\n')
    result = data.run()
    assert result.labelled() == ["a", "my b"]
    import labelgen

    assert labelgen.open_dataset(data.out).pairs == [("a", "my b", 0.5)]
    return "the pair (a, 'my b') is kept"


@case("22", "a refused rerun with another spec.eps")
def refused_rerun_names_keys(data):
    assert data.run().code == 0
    line = data.run("--set", "spec.eps=0.3").error_line()
    assert "spec.eps: 0.2 -> 0.3" in line
    return "one line listing 'spec.eps: 0.2 -> 0.3'"


@case("23", "export-features --images LIST.txt with a missing line and a damaged file")
def export_list(data):
    checkpoint = _tiny_checkpoint(data.base / "run")
    (data.root / "images" / "broken.jpg").write_bytes(b"not an image")
    listing = data.root / "list.txt"
    listing.write_text("images/a.jpg\nimages/gone.jpg\nimages/broken.jpg\n")
    result = cli("export-features", "--checkpoint", checkpoint, "--images", listing, "--out", data.base / "f.h5",
                 "--device", "cpu", "--no-progress")
    assert result.code == 0 and json.loads(result.stdout.splitlines()[-1])["written"] == 1
    assert "line 2 of list.txt" in result.stderr and "not found" in result.stderr
    assert "WARN" not in result.stderr, result.stderr
    return "1 written; line 2 reported missing by line; no OpenCV WARN lines"


def _tiny_checkpoint(run_dir: Path) -> Path:
    from labelgen.testing.train_batches import synthetic_batches
    from labelgen.train.loop import checkpoint_path, train
    from labelgen.train.model import GESS
    from labelgen.train.train_recipe import Config, ModelConfig

    config = Config()
    config.model = ModelConfig(widths=[8, 16, 16, 32], depths=[1, 1, 1], fused=16, descriptor_dim=16)
    config.train.steps = 1
    train(GESS(config.model), synthetic_batches(1, 1, hw=(16, 16)), config, run_dir, progress=False)
    return checkpoint_path(run_dir)


TRAIN_TINY = ["--set", "model.widths=[8, 16, 16, 32]", "--set", "model.depths=[1, 1, 1]", "--set", "model.fused=16",
              "--set", "model.descriptor_dim=16", "--set", "data.crop=16", "--set", "data.grid=4",
              "--set", "train.batch_size=1", "--steps", "2", "--device", "cpu", "--no-progress"]


@case("24", "two `labelgen train` runs with seed 0 on CPU")
def train_reproducible(data):
    assert data.run().code == 0
    losses = []
    for k in range(2):
        result = cli("train", "--data", data.out, "--run-dir", data.base / f"train{k}", *TRAIN_TINY)
        assert result.code == 0, result.stderr
        losses.append(RowLog(data.base / f"train{k}").read())
    assert losses[0] == losses[1]
    return f"identical losses (first total {losses[0][0]['total']:.4f})"


@case("general", "a manifest line nested 10k levels deep")
def deep_manifest_line(data):
    manifest = data.base / "manifest.jsonl"
    manifest.write_text(deep_json(10_000) + "\n")
    line = data.run("--manifest", manifest).error_line()
    assert "manifest.jsonl" in line and "line 1" in line
    return "one line naming the manifest's line 1"


@case("general", "a folder named images/c.jpg and a recipe nested 5k levels deep")
def folder_as_image_and_deep_recipe(data):
    (data.root / "images" / "c.jpg").mkdir()
    result = data.run()
    assert result.labelled() == ["a", "b"] and result.left_out("c")["kind"] == "not_a_file"
    recipe = data.base / "deep.yaml"
    recipe.write_text("a: " + "[" * 5000 + "]" * 5000 + "\n")
    line = cli("run", recipe, "--root", data.root, "--out", data.base / "o2", *FAST).error_line()
    assert "deep.yaml" in line
    return "c left out [not_a_file]; the recipe: one line naming it"


@case("general", "--out inside a regular file")
def out_under_a_file(data):
    (data.base / "afile").write_text("x")
    line = data.run(out=data.base / "afile" / "out").error_line()
    assert "afile" in line
    return "one line naming the path"


# ---------------------------------------------------------------------------------------------- runners
@pytest.mark.parametrize("fault", CASES, ids=[c.name for c in CASES])
def test_fault(fault: Case, tmp_path):
    fault.check(Tiny(tmp_path))


def table() -> list[tuple[str, str, str, str]]:
    """(item, case, fault, outcome or FAILED: reason) for every case."""
    rows = []
    for fault in CASES:
        with tempfile.TemporaryDirectory() as base:
            try:
                outcome = fault.check(Tiny(Path(base)))
            except Exception as err:  # noqa: BLE001 - the table reports it
                outcome = f"FAILED: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"[:200]
        rows.append((fault.item, fault.name, fault.fault, outcome))
    return rows


if __name__ == "__main__":
    rows = table()
    print("| item | case | fault | outcome |\n|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    sys.exit(1 if any(row[3].startswith("FAILED") for row in rows) else 0)
