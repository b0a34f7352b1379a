"""Helpers for tests that run `labelgen run` as a user would: its own process, on 12 small demo views (the
`tree` fixture of tests/engine/conftest.py)."""
import contextlib
import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass

RECIPE = "input: {kind: manifest, normals: given}\nengine: {scheduler: processes, workers: 2}\n"
MANY = 120   # rows of the tree's many.jsonl: its 12 views, 10 times over under other names


@dataclass(frozen=True)
class Run:
    """--set values and the manifest (of the tree) of a test run."""

    settings: tuple[str, ...]
    manifest: str = "manifest.jsonl"

    def plus(self, *settings: str) -> "Run":
        return Run((*self.settings, *settings), self.manifest)


FAST = Run(("keypoints.num_homographies=2", "output.shard_size=4"))
# 120 one-sample shards: a run long enough to interfere with in the middle, on any machine
SLOW = Run(("keypoints.num_homographies=24", "output.shard_size=1"), "many.jsonl")


def write_many(tree) -> None:
    lines = (tree / "manifest.jsonl").read_text().splitlines()
    with open(tree / "many.jsonl", "w") as handle:
        handle.writelines(json.dumps({**json.loads(lines[k % len(lines)]), "name": f"copy{k // len(lines)}/"
                                     f"{json.loads(lines[k % len(lines)])['name']}"}) + "\n" for k in range(MANY))


def command(tree, out, run: Run, *extra) -> list[str]:
    args = [sys.executable, "-m", "labelgen.cli", "run", str(tree / "recipe.yaml"), "--manifest",
            str(tree / run.manifest), "--root", str(tree), "--out", str(out), "--no-progress"]
    for setting in run.settings:
        args += ["--set", setting]
    return args + list(extra)


STARTED: list[subprocess.Popen] = []   # stopped after each test by conftest's stop_started_runs


def start(args, cwd) -> subprocess.Popen:
    proc = subprocess.Popen(args, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    STARTED.append(proc)
    return proc


def stop_started() -> None:
    """Kill the process group of every run a test started (what is left of it after a failed assertion, a
    timeout or a killed client): an orphaned run or worker would hold its ports into the next tests."""
    while STARTED:
        proc = STARTED.pop()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()


def finish(proc: subprocess.Popen, timeout: float = 240) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def digests(out) -> list[str]:
    return [shard["sha256"] for shard in json.loads((out / "index.json").read_text())["shards"]]


def markers(out) -> int:
    return len(list((out / "shards").glob("shard-*.json")))


def temps(out) -> list:
    return [p.name for p in [*out.glob("*.tmp-*"), *(out / "shards").glob("*.tmp-*")]]
