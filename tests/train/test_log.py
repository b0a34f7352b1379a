import errno

import pytest

from labelgen.cli import main
from labelgen.errors import InputError, OutputError
from labelgen.train.log import RowLog, loss_figure

ROWS = [{"step": s, "epoch": 0, "lr": 0.1, "total": 1.0 / s} for s in range(1, 5)]


def test_rows_are_appended_not_rewritten(tmp_path):
    log = RowLog(tmp_path)
    log.start()
    log.append(ROWS[:2])
    before = (tmp_path / "losses.jsonl").read_bytes(), (tmp_path / "losses.csv").read_bytes()
    log.append(ROWS[2:])
    after = (tmp_path / "losses.jsonl").read_bytes(), (tmp_path / "losses.csv").read_bytes()
    assert all(new.startswith(old) and len(new) > len(old) for old, new in zip(before, after))
    assert log.read() == ROWS
    assert (tmp_path / "losses.csv").read_text().splitlines()[0] == "step,epoch,lr,total"


def test_resume_keeps_the_rows_up_to_the_checkpoint_and_skips_a_cut_line(tmp_path):
    log = RowLog(tmp_path)
    log.start()
    log.append(ROWS)
    with open(tmp_path / "losses.jsonl", "a") as handle:
        handle.write('{"step": 5, "tot')  # a crash mid-append
    assert [row["step"] for row in log.read()] == [1, 2, 3, 4]
    resumed = RowLog(tmp_path)
    resumed.start(up_to_step=2)
    assert resumed.read() == ROWS[:2] and len((tmp_path / "losses.csv").read_text().splitlines()) == 3


def test_a_damaged_line_inside_the_log_is_a_typed_error(tmp_path):
    (tmp_path / "losses.jsonl").write_text('{"step": 1}\nnot json\n{"step": 3}\n')
    with pytest.raises(InputError, match="line 2"):
        RowLog(tmp_path).read()


def test_a_full_disk_leaves_no_partial_row(tmp_path, monkeypatch):
    log = RowLog(tmp_path)
    log.start()
    log.append(ROWS[:1])
    before = (tmp_path / "losses.jsonl").read_bytes()
    real_open = open

    class FullDisk:
        def __init__(self, handle):
            self.handle = handle

        def __getattr__(self, name):
            return getattr(self.handle, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.handle.close()

        def write(self, data):
            self.handle.write(data[:5])
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "losses.jsonl"))

    monkeypatch.setattr("builtins.open", lambda path, mode="r", *a, **k: FullDisk(real_open(path, mode, *a, **k))
                        if mode == "ab" else real_open(path, mode, *a, **k))
    with pytest.raises(OutputError) as caught:
        log.append(ROWS[1:])
    assert caught.value.kind == "disk_full"
    monkeypatch.undo()
    assert (tmp_path / "losses.jsonl").read_bytes() == before


def test_train_plot_draws_a_run_and_names_a_missing_log(tmp_path, capsys):
    log = RowLog(tmp_path)
    log.start()
    log.append(ROWS)
    assert main(["train", "plot", str(tmp_path)]) == 0
    assert (tmp_path / "losses.png").stat().st_size > 1000
    assert main(["train", "plot", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("labelgen train: error:") and "no loss rows" in err and len(err.splitlines()) == 1


def test_the_plot_has_integer_step_ticks_and_the_validation_total():
    import matplotlib.pyplot as plt

    fig = loss_figure(ROWS[:2], [{"step": 2, "loss/total": 0.4}])
    ax = fig.axes[0]
    ticks = [t for t in ax.get_xticks() if 1 <= t <= 2]
    assert ticks and all(float(t).is_integer() for t in ticks)
    assert [line.get_label() for line in ax.get_lines()] == ["total", "val total"]
    plt.close(fig)
