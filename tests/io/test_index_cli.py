import json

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
