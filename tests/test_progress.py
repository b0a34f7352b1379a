"""Progress on a terminal is tqdm's bar; in a batch log (a file, a pipe) one line every N seconds."""
import io
import subprocess
import sys
from pathlib import Path

from labelgen.progress import EVERY_ENV, LineProgress, progress_bar

REPO = Path(__file__).resolve().parents[1]


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_log_gets_a_line_per_interval_and_one_at_the_end(monkeypatch):
    monkeypatch.setenv(EVERY_ENV, "10")
    log, clock = io.StringIO(), Clock()
    with progress_bar(total=400, desc="train", unit="step", stream=log, clock=clock) as bar:
        assert isinstance(bar, LineProgress)
        for step in range(400):
            clock.now = step * 0.1          # 40 s in all
            bar.set_postfix({"total": f"{5 - step / 100:.3g}"})
            bar.update(1)
    lines = log.getvalue().splitlines()
    assert len(lines) == 4 and "\r" not in log.getvalue()  # at 10, 20, 30 s and the end
    assert lines[0].startswith("train: 101/400 (25%) step, ") and "left [total=" in lines[0]
    assert lines[-1].startswith("train: 400/400 (100%) step") and "left" not in lines[-1]


def test_iterating_counts_and_a_bar_that_did_nothing_writes_nothing(monkeypatch):
    monkeypatch.setenv(EVERY_ENV, "1e9")
    log = io.StringIO()
    assert list(progress_bar([1, 2, 3], desc="pose sift", unit="pair", stream=log)) == [1, 2, 3]
    assert len(log.getvalue().splitlines()) == 1 and log.getvalue().startswith("pose sift: 3/3 (100%) pair, ")
    idle = io.StringIO()
    progress_bar(total=5, desc="x", stream=idle, initial=5).close()  # a resumed run with nothing left
    assert idle.getvalue() == ""


def test_a_terminal_gets_tqdm_and_a_bad_interval_the_default(monkeypatch):
    from tqdm import tqdm

    assert isinstance(progress_bar(total=3, desc="x", stream=Terminal()), tqdm)
    monkeypatch.setenv(EVERY_ENV, "soon")
    assert progress_bar(total=3, desc="x", stream=io.StringIO()).every_s == 30.0


def test_labelgen_run_into_a_log_file_writes_lines_not_bar_redraws(tmp_path):
    done = subprocess.run([sys.executable, "-c", "from labelgen.cli import main; raise SystemExit(main())",
                           "run", "pipelines/demo.yaml", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=600, check=False, cwd=REPO)
    assert done.returncode == 0, done.stderr
    progress = [line for line in done.stderr.splitlines() if line.startswith("labelgen run: 12/12")]
    assert "\r" not in done.stderr and len(progress) == 1
