import re

from labelgen.cli import main


def test_check_prints_class_rule_and_unmapped(tmp_path, capsys):
    vocab = tmp_path / "vocab.txt"
    vocab.write_text("sky-other-merged\nxyzzy, building\nflux capacitor\nTrees\n")
    assert main(["taxonomy", "check", str(vocab)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert "volatile" in lines[1] and "name" in lines[1] and "coco_panoptic133" in lines[1]
    assert "stable" in lines[2] and "via 'building'" in lines[2]
    assert "unmapped" in lines[3]
    assert "short_term" in lines[4] and "plural" in lines[4]
    assert "4 entries, 3 mapped, 1 unmapped" in out
    assert out.rstrip().endswith("2  flux capacitor")


def test_check_with_user_table(tmp_path, capsys):
    vocab, table = tmp_path / "vocab.txt", tmp_path / "mine.csv"
    vocab.write_text("flux capacitor\n")
    table.write_text("name,category\nflux capacitor,dynamic\n")
    assert main(["taxonomy", "check", str(vocab), "--table", str(table)]) == 0
    assert "dynamic" in capsys.readouterr().out.splitlines()[1]


def test_check_missing_vocabulary_is_a_clean_error(tmp_path, capsys):
    assert main(["taxonomy", "check", str(tmp_path / "none.txt")]) == 2
    assert "vocabulary file not found" in capsys.readouterr().err


def test_show(capsys):
    assert main(["taxonomy", "show"]) == 0
    out = capsys.readouterr().out
    assert "ade20k150" in out and "coco_panoptic133" in out and "conflict 'ground'" in out
    assert "hash: " in out


def test_check_names_the_config_key_that_unmapped_entries_follow(tmp_path, capsys):
    """It said `semantics.unknown`, a key `labelgen run --set` refuses; the key is spec.unknown."""
    from labelgen.engine.run_recipe import load_run_config

    vocab = tmp_path / "vocab.txt"
    vocab.write_text("flux capacitor\n")
    assert main(["taxonomy", "check", str(vocab)]) == 0
    line = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("unmapped ("))
    key = re.search(r"--set ([\w.]+)=", line).group(1)
    assert load_run_config(None, [f"{key}=stable", "input.root=/data"]).spec.unknown == "stable"
    assert "default ignore" in line
