"""OUT/run.log: labelgen's own log and, unless --verbose, dask's. dask logs to the console by default (a worker's
"Compute Failed" block with its traceback for every failed try, a nanny's restarts, a scheduler's warnings, and
Python warnings such as distributed's "Port 8787 is already in use" when another cluster holds the dashboard's
port); a run's console is for labelgen's lines, so those go to the file instead."""
from __future__ import annotations

import contextlib
import logging
from pathlib import Path

from ..output_layout import LOG_FILE

# and every logger under these that distributed's logging config gave a console handler of its own
# (distributed.client, tornado.application, bokeh, ...); "py.warnings": Python's warnings, once
# logging.captureWarnings is on
ROUTED_LOGGERS = ("distributed", "dask", "dask_jobqueue", "tornado", "bokeh", "py.warnings")
_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def _file_handler(path) -> logging.Handler:
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter(_FORMAT))
    return handler


def route_dask_logs(handler: logging.Handler, keep_console: bool = False) -> list:
    """Send dask's loggers and Python's warnings to `handler` (and, with keep_console, to where they went);
    returns what to pass to restore_dask_logs."""
    if not keep_console:
        logging.captureWarnings(True)
    saved = []
    for name in _routed_logger_names():
        logger = logging.getLogger(name)
        saved.append((logger, list(logger.handlers), logger.propagate))
        logger.handlers = [*(logger.handlers if keep_console else []), handler]
        logger.propagate = False
    return saved


def _routed_logger_names() -> list[str]:
    existing = [name for name, logger in logging.root.manager.loggerDict.items()
                if isinstance(logger, logging.Logger) and logger.handlers
                and name.startswith(tuple(f"{root}." for root in ROUTED_LOGGERS))]
    return [*ROUTED_LOGGERS, *sorted(existing)]


def restore_dask_logs(saved: list) -> None:
    if saved:
        logging.captureWarnings(False)
    for logger, handlers, propagate in saved:
        logger.handlers = handlers
        logger.propagate = propagate


@contextlib.contextmanager
def logging_into(out_dir: Path, verbose: bool = False):
    """labelgen's log (INFO and up) into OUT/run.log; yields route_dask(), which sends dask's there too (with
    verbose: also to the console). Call it before starting dask (from any thread): it imports distributed, whose
    import sets its loggers' handlers, so the routing must come after it; the run calls it in the thread that
    starts the workers, where that import overlaps the indexing."""
    handler = _file_handler(Path(out_dir) / LOG_FILE)
    labelgen = logging.getLogger("labelgen")
    labelgen.addHandler(handler)
    labelgen.setLevel(logging.INFO)
    # a handler of its own (the same file, appended to): dask sets the level of its loggers' handlers
    dask_handler = _file_handler(Path(out_dir) / LOG_FILE)
    saved: list = []

    def route_dask() -> None:
        import distributed  # noqa: F401

        if not saved:
            saved.extend(route_dask_logs(dask_handler, keep_console=verbose))
    try:
        yield route_dask
    finally:
        restore_dask_logs(saved)
        labelgen.removeHandler(handler)
        handler.close()
        dask_handler.close()


def worker_logs_into(path: str) -> None:
    """On a local worker process (whose stderr is the run's console): its dask log lines into OUT/run.log, and
    labelgen's, as in the run's own process (Python's last-resort handler printed its warnings on the console,
    once per task)."""
    route_dask_logs(_file_handler(path))
    labelgen = logging.getLogger("labelgen")
    labelgen.addHandler(_file_handler(path))
    labelgen.setLevel(logging.INFO)
