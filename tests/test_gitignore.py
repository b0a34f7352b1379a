"""The files the README's commands write into the checkout are ignored by git (.gitignore)."""
import fnmatch
import itertools
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUTPUT_FLAGS = ("--out", "-o", "--run-dir")
COMMAND = re.compile(r"labelgen (?:[^`\n\\]|\\\n)*")  # a command, over its lines ending in \


def readme_outputs(text: str) -> set[str]:
    """Relative paths the README's `labelgen ...` commands write (a manifest .jsonl with its pairs file);
    placeholders (OUT, DIR, RUN_DIR ...) and absolute paths are the user's own."""
    paths = set()
    for command in COMMAND.findall(text):
        words = command.replace("\\\n", " ").split()
        for flag, value in itertools.pairwise(words):
            if flag in OUTPUT_FLAGS and not value.startswith("/") and not re.search(r"[A-Z\[\]]", value):
                paths.add(value.rstrip("`,."))
                if value.endswith(".jsonl"):
                    paths.add(value.removesuffix(".jsonl") + ".pairs.jsonl")
    return paths


def ignored(path: str, patterns: list[str]) -> bool:
    """git's rule for the patterns used here: '/a/' ignores the folder a and all below it, '/a' the path a,
    a pattern without a slash any file or folder of that name."""
    parts = path.split("/")
    folders = ["/".join(parts[:k]) for k in range(1, len(parts))]   # the folders above the path
    for pattern in patterns:
        name = pattern.strip("/")
        if pattern.startswith("/") and pattern.endswith("/"):
            hit = any(fnmatch.fnmatchcase(folder, name) for folder in folders)
        elif pattern.startswith("/"):
            hit = fnmatch.fnmatchcase(path, name) or any(fnmatch.fnmatchcase(f, name) for f in folders)
        else:
            hit = any(fnmatch.fnmatchcase(part, name) for part in parts)
        if hit:
            return True
    return False


def test_what_the_readme_commands_write_is_ignored():
    outputs = readme_outputs((REPO / "README.md").read_text(encoding="utf-8"))
    assert {"out/demo", "preview.png", "runs/gess", "eval/hpatches", "eval/md1500"} <= outputs
    lines = (REPO / ".gitignore").read_text(encoding="utf-8").splitlines()
    patterns = [line.strip() for line in lines if line.strip() and not line.startswith("#")]
    assert [path for path in sorted(outputs) if not ignored(path, patterns)] == []


def test_the_ignore_rule_is_git_s():
    assert ignored("out/demo", ["/out/"]) and ignored("preview.png", ["/preview.png"])
    assert not ignored("pipelines/out", ["/out/"]) and not ignored("out", ["/out/x"])
    assert ignored("a/b/__pycache__/x.pyc", ["__pycache__/"]) and not ignored("eval/x", ["/out/"])
