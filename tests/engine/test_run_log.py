"""OUT/run.log holds labelgen's own lines and dask's (workers' too); the console holds only labelgen's."""
import logging
import warnings

from labelgen.engine.run_log import logging_into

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


def test_python_warnings_go_to_run_log_during_the_run_and_to_the_console_after(tmp_path, capfd):
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        with logging_into(tmp_path) as route_dask:
            route_dask()
            warnings.warn("Port 8787 is already in use.")
        assert "UserWarning: Port 8787 is already in use." in (tmp_path / "run.log").read_text()
        assert "8787" not in capfd.readouterr().err
        assert logging.getLogger("py.warnings").handlers == [] and warnings.showwarning is warnings._showwarning_orig


def test_every_logger_distributed_gave_a_console_handler_goes_to_run_log(tmp_path, capfd, monkeypatch):
    # distributed's logging config (at its import, outside pytest) gives these a stderr handler of their own
    import sys

    for name in ("tornado.application", "distributed.client"):
        logger = logging.getLogger(name)
        monkeypatch.setattr(logger, "handlers", [logging.StreamHandler(sys.stderr)])
        monkeypatch.setattr(logger, "propagate", False)
    with logging_into(tmp_path) as route_dask:
        route_dask()
        logging.getLogger("tornado.application").error("Exception in callback: sbatch failed")
        logging.getLogger("distributed.client").warning("client line")
    log = (tmp_path / "run.log").read_text()
    assert "tornado.application: Exception in callback" in log and "distributed.client: client line" in log
    assert capfd.readouterr().err == ""
