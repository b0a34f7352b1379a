"""Helpers for tests that run `labelgen run` as a user would: its own process, on 12 small demo views."""
import json
import subprocess
import sys

FAST = ["keypoints.num_homographies=2", "output.shard_size=4"]
RECIPE = "input: {kind: manifest, normals: given}\nengine: {scheduler: processes, workers: 2}\n"
SLOW = ["keypoints.num_homographies=24", "output.shard_size=1"]   # 12 shards of ~1 s each: time to interfere


def command(tree, out, settings, *extra) -> list[str]:
    args = [sys.executable, "-m", "labelgen.cli", "run", str(tree / "recipe.yaml"), "--manifest",
            str(tree / "manifest.jsonl"), "--root", str(tree), "--out", str(out), "--no-progress"]
    for setting in settings:
        args += ["--set", setting]
    return args + list(extra)


def start(args, cwd) -> subprocess.Popen:
    return subprocess.Popen(args, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def finish(proc: subprocess.Popen, timeout: float = 240) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def digests(out) -> list[str]:
    return [shard["sha256"] for shard in json.loads((out / "index.json").read_text())["shards"]]


def markers(out) -> int:
    return len(list((out / "shards").glob("shard-*.json")))


def temps(out) -> list:
    return [p.name for p in [*out.glob("*.tmp-*"), *(out / "shards").glob("*.tmp-*")]]
