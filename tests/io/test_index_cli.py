import json
import pickle

import numpy as np
import pytest

from labelgen.cli import main
from labelgen.io.manifest import read_manifest, read_pairs


def test_index_megadepth_writes_manifest_pairs_problems(megadepth_root, capsys):
    out = megadepth_root / "out" / "md.jsonl"
    code = main(["index", "megadepth", "--root", str(megadepth_root), "--scene-info", "scene_info",
                 "--trust-pickle", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    assert "samples: 2  pairs: 1  problems: 1 (missing_depth 1)" in printed
    assert len(read_manifest(out)) == 2 and len(read_pairs(out.with_name("md.pairs.jsonl"))) == 1
    problems = json.loads(out.with_name("md.problems.json").read_text())
    assert [p["kind"] for p in problems] == ["missing_depth"]


def test_nothing_usable_exits_one_printing_the_first_problem(megadepth_root, capsys):
    """It said only "see the problems file for why" (also over an empty problems file)."""
    out = megadepth_root / "md.jsonl"
    assert main(["index", "megadepth", "--root", str(megadepth_root), "--out", str(out)]) == 1
    printed = capsys.readouterr().out.strip().splitlines()
    assert "no_intrinsics 5" in printed[0] and out.exists() and out.read_text() == ""
    first = json.loads(out.with_name("md.problems.json").read_text())[0]
    assert printed[-1] == f"no usable sample found; the first problem: [no_intrinsics] {first['path']}: " \
                          f"{first['message']} ({first['hint']})"
    empty = megadepth_root / "empty"
    (empty / "images").mkdir(parents=True)
    assert main(["index", "folder", "--root", str(empty), "--out", str(out)]) == 1
    assert capsys.readouterr().out.strip().splitlines()[-1] == "no usable sample found; the input names none"


def test_untrusted_pickle_exits_two_with_the_reason(megadepth_root, capsys):
    code = main(["index", "megadepth", "--root", str(megadepth_root), "--scene-info", "scene_info",
                 "--out", str(megadepth_root / "md.jsonl")])
    assert code == 2 and "--trust-pickle" in capsys.readouterr().err


def test_scenes_and_exclude_test_are_exclusive(megadepth_root):
    with pytest.raises(SystemExit):
        main(["index", "megadepth", "--root", str(megadepth_root), "--scenes", "0001", "--exclude-test",
              "--out", "x.jsonl"])


def test_index_folder(tmp_path, capsys):
    (tmp_path / "images").mkdir()
    assert main(["index", "folder", "--root", str(tmp_path), "--out", str(tmp_path / "f.jsonl")]) == 1
    assert "samples: 0" in capsys.readouterr().out


def test_pixel_limit_and_outside_root_flags(megadepth_root, tmp_path_factory, capsys):
    args = ["index", "megadepth", "--root", str(megadepth_root), "--scene-info", "scene_info", "--trust-pickle",
            "--out", str(megadepth_root / "md.jsonl")]
    assert main([*args, "--max-pixels", "100"]) == 1
    assert "too_many_pixels 3" in capsys.readouterr().out  # 16 x 24 images
    image = megadepth_root / "phoenix/S6/zl548/MegaDepth_v1/0001/dense0/imgs/a.jpg"
    moved = tmp_path_factory.mktemp("outside") / "a.jpg"
    image.rename(moved)
    image.symlink_to(moved)
    assert main(args) == 0 and "outside_root 1" in capsys.readouterr().out
    assert main([*args, "--allow-outside-root"]) == 0 and "outside_root" not in capsys.readouterr().out
    assert main([*args, "--max-pixels", "0"]) == 2 and "--max-pixels must be >= 1" in capsys.readouterr().err


@pytest.fixture
def megadepth1500_like(tmp_path):
    """A MegaDepth-1500-style download: Undistorted_SfM images, no depth maps, and its scene_info as LoFTR's
    megadepth_test_1500_scene_info files are (pickled dicts), one of them listing pair (0, 1) twice, the second
    time with another overlap."""
    from labelgen.testing.eval_scenes import make_pose_scene
    from labelgen.testing.loftr_files import pickle_scene_infos

    make_pose_scene(tmp_path, n_views=3, hw=(60, 80))
    info, = pickle_scene_infos(tmp_path / "scene_info")
    with open(info, "rb") as handle:
        data = pickle.load(handle)
    data["pair_infos"].append(((0, 1), 0.4, np.zeros((0, 2))))
    with open(info, "wb") as out:
        pickle.dump(data, out, protocol=4)
    return tmp_path


def test_an_evaluation_index_keeps_every_listed_pair_of_loftrs_pickled_files(megadepth1500_like, capsys):
    from labelgen.eval.pose import load_pose_pairs

    root, out = megadepth1500_like, megadepth1500_like / "md1500.jsonl"
    args = ["index", "megadepth", "--root", str(root), "--scene-info", "scene_info", "--allow-missing-depth",
            "--out", str(out)]
    assert main(args) == 2
    assert "pickled dict" in capsys.readouterr().err
    assert main([*args, "--trust-pickle"]) == 0
    assert "samples: 3  pairs: 4 as listed (1 listed twice)  problems: 0" in capsys.readouterr().out
    assert [pair[:2] for pair in read_pairs(out.with_name("md1500.pairs.jsonl"))] == [
        ("0015/view000", "0015/view001"), ("0015/view000", "0015/view002"), ("0015/view001", "0015/view002"),
        ("0015/view000", "0015/view001")]
    assert len(load_pose_pairs(out, root)) == 4    # the evaluation scores every listed entry


def test_a_training_pair_index_drops_the_repeats_and_says_so(megadepth1500_like, tmp_path):
    from labelgen.engine.stages.index import index_inputs
    from labelgen.io.megadepth import MegaDepthInput

    cfg = MegaDepthInput(root=str(megadepth1500_like), scene_info="scene_info", trust_pickle=True,
                         allow_missing_depth=True, min_overlap=0.0)
    indexed = index_inputs(cfg, tmp_path / "out")
    assert indexed.duplicate_pairs == 1 and len(indexed.result.pairs) == 3
    assert indexed.result.pairs[0] == ("0015/view000", "0015/view001", 0.5)   # the first entry is kept
    assert len(read_pairs(tmp_path / "out" / "manifest.pairs.jsonl")) == 3
