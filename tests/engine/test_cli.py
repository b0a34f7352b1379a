import multiprocessing.forkserver
from pathlib import Path

import pytest

import labelgen
from labelgen.cli import main
from labelgen.engine import run_recipe
from labelgen.errors import ConfigError
from labelgen.io.policy import OUTSIDE_ROOT_HINT

RECIPE = Path(__file__).resolve().parents[2] / "pipelines" / "demo.yaml"  # engine.scheduler: processes


@pytest.fixture
def started(monkeypatch):
    """What `labelgen run` does up to loading its recipe, in order: "fork server", "recipe" (then it stops)."""
    events = []
    monkeypatch.setattr(multiprocessing.forkserver, "ensure_running", lambda: events.append("fork server"))

    def load(*args, **kwargs):
        events.append("recipe")
        raise ConfigError("stop here")
    monkeypatch.setattr(run_recipe, "load_run_config", load)
    return events


def test_a_run_of_worker_processes_starts_their_fork_server_before_its_recipe_loads(started, tmp_path):
    assert main(["run", str(RECIPE), "--out", str(tmp_path / "out")]) == 2
    assert started == ["fork server", "recipe"]


@pytest.mark.parametrize("flags", [
    ["--scheduler", "threads"],
    ["--set", "engine.scheduler=threads"],
    ["--scheduler", "tcp://127.0.0.1:8786"],
    ["--cluster", "slurm"],
    ["--set", "engine.workers=many"],  # an engine that does not build: the recipe's load reports it
])
def test_a_run_without_local_worker_processes_starts_no_fork_server(started, tmp_path, flags):
    assert main(["run", str(RECIPE), "--out", str(tmp_path / "out"), *flags]) == 2
    assert started == ["recipe"]


def test_a_recipe_without_processes_starts_no_fork_server(started, tmp_path):
    recipe = tmp_path / "threads.yaml"
    recipe.write_text(RECIPE.read_text().replace("scheduler: processes", "scheduler: threads"))
    assert main(["run", str(recipe), "--out", str(tmp_path / "out")]) == 2
    assert started == ["recipe"]


MEGADEPTH_GT = RECIPE.with_name("megadepth_gt.yaml")
QUICK = ["--scheduler", "threads", "--workers", "1", "--set", "keypoints.enabled=false", "--set",
         "input.exclude_test=false", "--set", "input.scene_info=scene_info_0.1_0.7"]


def test_a_failed_start_leaves_its_folder_open_to_the_hinted_fix(demo_tree, tmp_path, capsys):
    root, _ = demo_tree
    out = tmp_path / "out"
    assert main(["run", str(MEGADEPTH_GT), "--root", str(root), "--out", str(out), *QUICK]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("labelgen run: error: ") and "\n" not in err
    assert "labelgen run: --set input.trust_pickle=true" in err      # a flag `labelgen run` has
    fix = ["--set", "input.trust_pickle=true"]
    assert main(["run", str(MEGADEPTH_GT), "--root", str(root), "--out", str(out), *QUICK, *fix, "--no-progress"]) == 0
    assert "labelgen run: 6/6 samples" in capsys.readouterr().out


def test_a_root_without_the_scene_info_says_what_was_looked_for(demo_tree, tmp_path, capsys):
    root, _ = demo_tree
    wrong = root / "phoenix"
    assert main(["run", str(MEGADEPTH_GT), "--root", str(wrong), "--out", str(tmp_path / "out"), *QUICK]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"labelgen run: error: {wrong}/scene_info_0.1_0.7: no such scene_info folder or file ({wrong} "
                   "holds no phoenix/S6/zl548/MegaDepth_v1 either: is --root the folder that holds phoenix/?)")


def test_a_root_without_the_recipes_scene_info_names_the_scene_info_folder_it_holds(demo_copy, tmp_path, capsys):
    """The recipe's default scene_info/ missing printed a 350-character line naming two commands' flags, and did
    not notice the LoFTR scene_info_0.1_0.7/ beside it."""
    root, _ = demo_copy
    args = ["run", str(MEGADEPTH_GT), "--root", str(root), "--out", str(tmp_path / "out"), "--no-progress"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"labelgen run: error: {root}/scene_info: no such scene_info folder or file ({root} holds "
                   "scene_info_0.1_0.7/: labelgen run: --set input.scene_info=scene_info_0.1_0.7; labelgen index "
                   "megadepth: --scene-info scene_info_0.1_0.7)")
    (root / "scene_info_0.1_0.7").rename(root / "scene_info")
    assert main([*args, "--set", "input.scene_info=elsewhere"]) == 2
    assert capsys.readouterr().err.strip().endswith(f"({root} holds scene_info/: labelgen run: --set "
                                                    "input.scene_info=scene_info; labelgen index megadepth: "
                                                    "--scene-info scene_info)")


def test_a_root_given_to_the_demo_which_reads_none_is_refused(tmp_path, capsys):
    """`labelgen run pipelines/demo.yaml --root DIR` exited 0 having labelled OUT/demo_data, DIR unread."""
    out = tmp_path / "out"
    assert main(["run", str(RECIPE), "--root", str(tmp_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("labelgen run: error: input.kind=demo generates its own data under OUT/ and reads no data "
                          f"root, so input.root (--root) {tmp_path} would go unused") and "\n" not in err
    assert "drop --root" in err and not out.exists()


@pytest.mark.parametrize("flags, waits", [
    (["--scheduler", "tcp://127.0.0.1:9"], "connecting to the dask scheduler at tcp://127.0.0.1:9 (waits up to 30 s"),
    (["--cluster", "slurm"], "asking the SLURM controller to accept the worker job (`sbatch --test-only`, up to 30 s)"),
])
def test_a_run_on_workers_it_does_not_start_says_what_it_waits_for_before_waiting(monkeypatch, tmp_path, capsys,
                                                                                 flags, waits):
    """A tcp:// scheduler that is not there took 30 s to fail, --cluster slurm with no controller 20 s, silent."""
    from labelgen.engine import run as engine_run

    def run(*args, **kwargs):   # where the run would connect: the line must be out already
        assert capsys.readouterr().out.startswith(f"labelgen run: {waits}")
        raise ConfigError("stopped where the waiting starts")
    monkeypatch.setattr(engine_run, "run", run)
    assert main(["run", str(RECIPE), "--out", str(tmp_path / "out"), *flags]) == 2
    assert "stopped where the waiting starts" in capsys.readouterr().err


def test_a_set_typo_is_blamed_on_set_not_the_recipe(tmp_path, capsys):
    assert main(["run", str(RECIPE), "--out", str(tmp_path / "out"), "--set", "spec.epss=0.3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("labelgen run: error: in --set: unknown config key(s) ['spec.epss']") and str(RECIPE) not in err
    recipe = tmp_path / "typo.yaml"
    recipe.write_text(RECIPE.read_text() + "spec: {epss: 0.3}\n")
    assert main(["run", str(recipe), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.startswith(f"labelgen run: error: {recipe}: unknown config key(s) ['spec.epss']")


def test_another_recipe_into_a_labelled_folder_leads_with_the_input_kind(demo_tree, tmp_path, capsys):
    root, _ = demo_tree
    out = tmp_path / "out"
    args = [*QUICK, "--set", "input.trust_pickle=true", "--no-progress"]
    assert main(["run", str(MEGADEPTH_GT), "--root", str(root), "--out", str(out), *args]) == 0
    capsys.readouterr()
    assert main(["run", str(RECIPE), "--out", str(out), "--scheduler", "threads"]) == 2
    err = capsys.readouterr().err
    assert 'different configuration, taxonomy or labelgen version (input.kind: "megadepth" -> "demo"' in err
    assert "not recorded" not in err


def demo_run_args(demo_tree, out) -> list[str]:
    """`labelgen run` of the demo recipe over the session's demo manifest: 6 samples in 3 shards of 2, threads."""
    root, manifest = demo_tree
    return ["run", str(RECIPE), "--manifest", str(manifest), "--root", str(root), "--out", str(out),
            "--scheduler", "threads", "--workers", "1", "--shard-size", "2", "--no-progress",
            "--set", "keypoints.enabled=false"]


def test_a_rerun_says_what_it_resumed_and_a_finished_one_that_there_is_nothing_to_do(demo_tree, tmp_path, capsys):
    out = tmp_path / "out"
    args = demo_run_args(demo_tree, out)
    assert main(args) == 0
    assert ") resumed" not in capsys.readouterr().out
    assert main(args) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "labelgen run: all 3 shard(s) already complete; nothing to do (6/6 samples, 0 failure(s) (0 left out at "
        f"indexing)) -> {out}")
    (out / "shards" / "shard-00001.h5").unlink()
    assert main(args) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("labelgen run: 6/6 samples in 3 shard(s) (4 samples in 2 of them resumed from an "
                           "earlier run), 0 failure(s)")


def test_a_limited_rerun_keeps_the_finished_dataset_whole_and_says_what_the_limit_selected(demo_tree, tmp_path,
                                                                                            capsys):
    """A --limit rerun of a finished run rewrote index.json with only the limited samples (inspect: 4 of 12)."""
    out = tmp_path / "out"
    args = demo_run_args(demo_tree, out)
    assert main(args) == 0
    shards = {path.name: path.read_bytes() for path in (out / "shards").glob("*.h5")}
    capsys.readouterr()
    for limit in ("2", "3"):   # 2 leaves shards 1 and 2 out; 3 cuts shard 1 in two
        assert main([*args, "--limit", limit]) == 0
        last = capsys.readouterr().out.splitlines()[-1]
        assert last.startswith("labelgen run: all 3 shard(s) already complete; nothing to do (6/6 samples")
        assert f"--limit {limit} selected the first {limit} samples, and the index also keeps the 4 samples " \
               "of 2 shard(s) an earlier run wrote in full" in last
        dataset = labelgen.open_dataset(out)
        assert len(dataset) == 6 and len(dataset.pairs) > 0
        assert {path.name: path.read_bytes() for path in (out / "shards").glob("*.h5")} == shards
    assert main(["verify", str(out)]) == 0
    fresh = tmp_path / "fresh"
    assert main([*demo_run_args(demo_tree, fresh), "--limit", "3"]) == 0   # a first limited run: 3 samples
    assert "3/3 samples in 2 shard(s)" in capsys.readouterr().out
    assert len(labelgen.open_dataset(fresh)) == 3


def test_when_nothing_is_found_the_paths_tried_and_the_root_are_printed(demo_tree, tmp_path, capsys):
    _, manifest = demo_tree
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    moved = elsewhere / manifest.name
    moved.write_text(manifest.read_text())   # the manifest alone: the root defaults to its folder
    assert main(["run", str(RECIPE), "--manifest", str(moved), "--out", str(tmp_path / "out"), "--scheduler",
                 "threads", "--no-progress"]) == 1
    captured = capsys.readouterr()
    first = next(line for line in captured.out.splitlines() if line.startswith("  failed "))
    assert "[missing_image] image file not found" in first and f"({elsewhere}/" in first
    assert (f"the samples' paths were read under {elsewhere} (the manifest's folder: pass --root DIR"
            in captured.err)


def test_a_bad_K_names_the_file_it_was_read_from(tmp_path, capsys):
    import json

    import cv2
    import numpy as np

    root = tmp_path / "mine"
    for stem in ("good", "nan"):
        (root / "images").mkdir(parents=True, exist_ok=True)
        (root / "depth").mkdir(exist_ok=True)
        cv2.imwrite(str(root / "images" / f"{stem}.jpg"), np.full((16, 24, 3), 128, np.uint8))
        np.save(root / "depth" / f"{stem}.npy", np.full((16, 24), 2.0, np.float32))
    K = [[20.0, 0, 12.0], [0, 20.0, 8.0], [0, 0, 1]]
    (root / "cameras.json").write_text(json.dumps({"good": {"K": K}, "nan": {"K": [[float("nan"), 0, 12.0], *K[1:]]}}))
    assert main(["run", str(RECIPE.with_name("folder.yaml")), "--root", str(root), "--out", str(tmp_path / "out"),
                 "--scheduler", "threads", "--set", "keypoints.enabled=false", "--set", "input.normals=depth",
                 "--no-progress"]) == 0
    failed = [line for line in capsys.readouterr().out.splitlines() if line.startswith("  failed ")]
    assert len(failed) == 1 and failed[0].startswith("  failed nan: [bad_intrinsics] K of nan must be finite")
    assert failed[0].endswith(f"({root / 'cameras.json'})")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["index_problems"][0]["hint"] == f"fix K of nan in {root / 'cameras.json'}"


def test_a_folder_given_as_the_manifest_points_to_the_manifest_inside(demo_tree, tmp_path, capsys):
    _, manifest = demo_tree
    out = tmp_path / "out"
    out.mkdir()
    assert main(["run", str(RECIPE), "--manifest", str(out), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"labelgen run: error: {out}: a manifest is a .jsonl file, not a folder (give the .jsonl file: "
                   "`labelgen run` keeps the manifest it indexed as OUT/manifest.jsonl, `labelgen index` writes it "
                   "where --out says)")
    (out / "manifest.jsonl").write_text(manifest.read_text())
    assert main(["run", str(RECIPE), "--manifest", str(out), "--out", str(tmp_path / "o2")]) == 2
    assert f"(did you mean {out / 'manifest.jsonl'}? `labelgen run` keeps" in capsys.readouterr().err


def test_a_run_that_will_compile_kernels_says_so_first(demo_tree, tmp_path, capsys, monkeypatch):
    import sys

    from labelgen.engine import startup

    kernels = tmp_path / "kernels_first_run.py"
    kernels.write_text("import numba\n\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(startup, "KERNEL_MODULES", (kernels.stem,))   # a fresh module: nothing cached for it
    root, manifest = demo_tree
    args = ["run", str(RECIPE), "--manifest", str(manifest), "--root", str(root), "--scheduler", "threads",
            "--set", "keypoints.enabled=false", "--no-progress"]
    try:
        assert main([*args, "--out", str(tmp_path / "a")]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert lines[0].startswith("labelgen run: compiling labelgen's kernels for this machine, once")
        assert lines[1].startswith("labelgen run: starting 6 samples")
        sys.modules[kernels.stem].twice(1)   # compiled: the next run says nothing of it
        assert main([*args, "--out", str(tmp_path / "b")]) == 0
        assert "compiling" not in capsys.readouterr().out
    finally:
        sys.modules.pop(kernels.stem, None)


MEGADEPTH_RUN = ["--scheduler", "threads", "--workers", "1", "--no-progress", "--set", "keypoints.enabled=false",
                 "--set", "input.trust_pickle=true", "--set", "input.scene_info=scene_info_0.1_0.7"]


def test_a_scene_index_refused_whole_is_counted_and_listed_by_run_and_inspect(demo_copy, tmp_path, capsys):
    root, _ = demo_copy
    bad = root / "scene_info_0.1_0.7" / "0002_0.npz"
    bad.write_bytes(bad.read_bytes()[:100])   # its scene's three images are never seen
    out = tmp_path / "out"
    assert main(["run", str(RECIPE.with_name("megadepth_gt.yaml")), "--root", str(root), "--out", str(out),
                 *MEGADEPTH_RUN]) == 0
    line = (f"index problem: [unreadable_scene_info] neither an npz (zip) archive nor a pickled dict (the two forms "
            f"of a scene_info file) ({bad})")
    printed = capsys.readouterr().out
    assert "0 failure(s) (0 left out at indexing), 1 index problem(s) of whole files or pairs" in printed
    assert f"  {line}\n" in printed
    assert main(["inspect", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "1 index problem(s) of whole files or pairs" in printed and f"  - {line}\n" in printed


def test_a_run_given_no_sample_says_so(demo_copy, tmp_path, capsys):
    root, _ = demo_copy
    for info in (root / "scene_info_0.1_0.7").glob("*.npz"):
        info.unlink()
    assert main(["run", str(RECIPE.with_name("megadepth_gt.yaml")), "--root", str(root), "--out",
                 str(tmp_path / "out"), *MEGADEPTH_RUN]) == 1
    error = capsys.readouterr().err
    assert f"no sample to label: {root} names none (an empty manifest, a scene_info folder" in error
    assert "could be labelled" not in error


def test_a_tree_symlinked_in_from_outside_the_root_prints_its_fix_once(demo_copy, tmp_path, capsys):
    root, _ = demo_copy
    store = tmp_path / "store"
    (root / "phoenix").rename(store)
    (root / "phoenix").symlink_to(store)   # as on clusters: the dataset lives elsewhere, linked into the root
    assert main(["run", str(RECIPE.with_name("megadepth_gt.yaml")), "--root", str(root), "--out",
                 str(tmp_path / "out"), *MEGADEPTH_RUN]) == 1
    printed = capsys.readouterr().out
    assert printed.count("[outside_root]") > 1
    fixes = [line for line in printed.splitlines() if line.startswith("  fix ")]
    assert fixes == ["  fix [outside_root]: " + OUTSIDE_ROOT_HINT]
    assert "--set input.allow_outside_root=true" in OUTSIDE_ROOT_HINT


@pytest.mark.parametrize("recipe, flags", [("megadepth_gt.yaml", []),
                                           ("megadepth_moge_odise.yaml", ["--set", "input.segmentation=segmentation"])])
def test_the_megadepth_recipes_label_a_tree_whose_scene_info_are_loftrs_pickled_dicts(demo_copy, tmp_path, capsys,
                                                                                       recipe, flags):
    """LoFTR's megadepth_indices/scene_info_0.1_0.7/*.npz are pickled dicts, not npz archives; here one of
    them lists a pair twice, which the dataset's pair index keeps once."""
    import pickle

    from labelgen.testing.loftr_files import pickle_scene_infos

    root, _ = demo_copy
    first, _ = pickle_scene_infos(root / "scene_info_0.1_0.7")
    with open(first, "rb") as handle:
        info = pickle.load(handle)
    info["pair_infos"].append(info["pair_infos"][0])
    with open(first, "wb") as out:
        pickle.dump(info, out, protocol=4)
    out = tmp_path / "out"
    assert main(["run", str(RECIPE.with_name(recipe)), "--root", str(root), "--out", str(out), *MEGADEPTH_RUN,
                 "--set", "input.exclude_test=false", *flags]) == 0
    printed = capsys.readouterr().out
    assert " and 6 pairs (1 duplicate dropped) in " in printed and "6/6 samples" in printed
    assert main(["verify", str(out)]) == 0
    pairs = [(i, j) for i, j, _ in labelgen.open_dataset(out).pairs]
    assert len(pairs) == len({frozenset(pair) for pair in pairs}) > 0
