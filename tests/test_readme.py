"""The README's runnable blocks (fenced ```sh) run as written, in order, in a fresh checkout-like folder, and
data_manifests/example's regeneration commands give the manifest shipped beside them."""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RUNNABLE = re.compile(r"^```sh\n(.*?)^```", re.DOTALL | re.MULTILINE)

pytestmark = pytest.mark.slow


def runnable_blocks(page: Path) -> list[str]:
    """The page's ```sh blocks, in order: commands a reader runs as written."""
    return RUNNABLE.findall(page.read_text(encoding="utf-8"))


def run_blocks(blocks: list[str], cwd: Path) -> None:
    """Runs each block with bash -e in cwd, with this interpreter's scripts (labelgen) first on PATH."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    for block in blocks:
        done = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=cwd, env=env, text=True,
                              capture_output=True, timeout=900, check=False)
        assert done.returncode == 0, f"{block}\nexit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"


def test_the_readme_tour_runs_as_written(tmp_path):
    blocks = runnable_blocks(REPO / "README.md")
    assert len(blocks) >= 3
    shutil.copytree(REPO / "pipelines", tmp_path / "pipelines")
    quick_start = "labelgen run pipelines/demo.yaml --out out/demo --no-progress"  # the tour starts from it
    run_blocks([quick_start, *blocks], tmp_path)
    assert (tmp_path / "preview.png").is_file() and (tmp_path / "out/demo_val/manifest.jsonl").is_file()
    assert (tmp_path / "runs/demo/checkpoints/last.pt").is_file()
    assert (tmp_path / "eval/demo/results.json").is_file() and (tmp_path / "out/gess.ts").is_file()
    assert len(list((tmp_path / "runs/demo/eval").glob("step-*/metrics.json"))) >= 2


def test_the_example_manifest_regenerates_as_shipped(tmp_path):
    example = REPO / "data_manifests" / "example"
    blocks = runnable_blocks(example / "README.md")
    assert blocks
    (tmp_path / "data_manifests").mkdir()
    run_blocks(blocks, tmp_path)
    for name in ("demo.jsonl", "demo.pairs.jsonl"):
        written = (tmp_path / "data_manifests" / "example" / name).read_text(encoding="utf-8")
        assert written == (example / name).read_text(encoding="utf-8"), name
