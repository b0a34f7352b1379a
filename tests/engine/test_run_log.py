"""OUT/run.log holds labelgen's own lines and dask's (workers' too); the console holds only labelgen's."""
from .runs import FAST, command, finish, start


def test_run_log_holds_labelgen_and_dask_lines_and_the_console_only_labelgen_s(tree, tmp_path):
    out = tmp_path / "out"
    code, stdout, err = finish(start(command(tree, out, FAST), tmp_path))
    assert code == 0, err
    log = (out / "run.log").read_text()
    assert "INFO labelgen.engine: shard 0: 4 samples" in log and "labelgen.engine: removed 0 temp file(s)" in log
    assert "distributed.worker" in log   # the local worker processes' lines
    assert "distributed" not in stdout + err
    assert [line.split(":")[0] for line in stdout.splitlines()] == ["labelgen run"] * len(stdout.splitlines())
