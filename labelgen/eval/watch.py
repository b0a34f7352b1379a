"""`labelgen eval watch RUN_DIR`: evaluate a training run's checkpoints as they appear, beside the training (another
device or node; training never waits for it). Each checkpoint is copied, verified by its checksum (a half-written
or damaged one is never evaluated), evaluated once per step by the `labelgen eval` protocols into
RUN_DIR/eval/step-NNNNNNN/<protocol>/, and logged to RUN_DIR/tb under eval/*; RUN_DIR/eval/best.pt is the best by
the metric named. A step's metrics.json marks it done, so a restarted watcher evaluates nothing twice."""
from __future__ import annotations

import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

from ..errors import ConfigError, InputError
from ..files.atomic import atomic_write
from .protocol import CACHE_DIR, RESULTS_FILE

EVAL_DIR, METRICS_FILE, BEST, BEST_JSON = "eval", "metrics.json", "best.pt", "best.json"
STEP_NAME = re.compile(r"step-(\d+)\.pt")
INCOMING = ".incoming-"  # + the checkpoint's name: the copy being verified (not a files.atomic temp name, which
# `labelgen train` removes at its start)

WATCH_HELP = """\
Follow a labelgen train run directory (local or on a shared filesystem) and evaluate every checkpoint that
appears (checkpoints/step-NNNNNNN.pt, kept with train.keep_last, and last.pt) once per step: copied, verified
by its checksum, evaluated by --pose and/or --homography into RUN_DIR/eval/step-NNNNNNN/<protocol>/ (the
protocols of `labelgen eval`), logged to RUN_DIR/tb as eval/<protocol>/<metric>; RUN_DIR/eval/best.pt (and
best.json) is the checkpoint of the best --best. Stops once the run's final step (train.steps) is evaluated,
or after one pass with --once; a restart evaluates no step twice (RUN_DIR/eval/step-*/metrics.json)."""


def step_dir(eval_dir: Path, step: int) -> Path:
    return eval_dir / f"step-{step:07d}"


def protocol_metrics(protocol, results: dict) -> dict[str, float]:
    """{"<protocol>/<metric>": value} of one extractor's results.json (higher is better for each)."""
    if protocol.name == "homography":
        flat = {f"mma@{t}": value for t, value in results["mma"].items()}
        flat |= {key: value for key, value in results.items() if key.startswith("auc@")}
    else:
        flat = {key: value for key, value in results.items() if key.startswith("auc@")}
    return {f"{protocol.name}/{key}": float(value) for key, value in flat.items()}


def metric_names(protocols: list) -> list[str]:
    """Every metric the protocols give (what --best may name)."""
    from .homography import MMA_KEYS
    from .metrics import AUC_THRESHOLDS

    names = []
    for protocol in protocols:
        if protocol.name == "homography":
            names += [f"homography/mma@{t}" for t in MMA_KEYS] + [f"homography/auc@{t:g}" for t in protocol.auc_px]
        else:
            names += [f"pose/auc@{t}" for t in AUC_THRESHOLDS]
    return names


class Watcher:
    """The evaluation state of one run: the steps done (from their metrics.json), the best so far, the board."""

    def __init__(self, run_dir: Path, protocols: list, *, best: str, extractor_options: dict):
        self.run_dir, self.protocols, self.best_metric = Path(run_dir), protocols, best
        self.options = extractor_options
        self.eval_dir = self.run_dir / EVAL_DIR
        if best not in metric_names(protocols):
            raise ConfigError(f"--best {best}: not a metric of the protocols asked for",
                              hint=f"use one of {', '.join(metric_names(protocols))}")
        self.done: dict[int, dict] = {}
        self.seen: dict[str, tuple] = {}  # checkpoint file -> (inode, size, mtime) when last looked at
        self.board = None
        self.final_done = False

    def load_done(self) -> None:
        for path in sorted(self.eval_dir.glob(f"step-*/{METRICS_FILE}")):
            try:
                record = json.loads(path.read_text(encoding="utf-8"))
                self.done[int(record["step"])] = record
            except (OSError, ValueError, KeyError, TypeError) as err:
                print(f"labelgen eval watch: {path}: unreadable ({err}); that step is evaluated again",
                      file=sys.stderr)

    def best(self) -> dict | None:
        scored = [r for r in self.done.values() if r["evaluated"] and self.best_metric in r["metrics"]]
        return max(scored, key=lambda r: (r["metrics"][self.best_metric], -r["step"]), default=None)

    def candidates(self) -> list[Path]:
        """The run's checkpoints not yet looked at in their present version: step-N.pt of steps not done, oldest
        first, then last.pt."""
        folder = self.run_dir / "checkpoints"
        steps = sorted((int(m.group(1)), p) for p in folder.glob("step-*.pt") if (m := STEP_NAME.fullmatch(p.name)))
        paths = [p for step, p in steps if step not in self.done] + [folder / "last.pt"]
        fresh = []
        for path in paths:
            try:
                stat = path.stat()
            except FileNotFoundError:
                continue
            if self.seen.get(path.name) != (stat.st_ino, stat.st_size, stat.st_mtime_ns):
                self.seen[path.name] = (stat.st_ino, stat.st_size, stat.st_mtime_ns)
                fresh.append(path)
        return fresh

    def snapshot(self, path: Path) -> tuple[Path, dict] | None:
        """A verified copy of `path` as eval/step-N/step-N.pt and its state; None when it vanished (pruned by
        train.keep_last), is damaged (said once) or its step is done."""
        from ..train.checkpoint import load_checkpoint

        incoming = self.eval_dir / f"{INCOMING}{path.name}"
        try:
            shutil.copyfile(path, incoming)
        except FileNotFoundError:
            print(f"labelgen eval watch: {path.name} was removed before it could be copied (train.keep_last); "
                  "skipped", file=sys.stderr)
            return None
        try:
            state = load_checkpoint(incoming)
        except InputError as err:
            incoming.unlink()
            print(f"labelgen eval watch: skipped {path}: {err.message}", file=sys.stderr)
            return None
        final = state["config"].get("train", {}).get("steps") if isinstance(state["config"], dict) else None
        self.final_done |= final is not None and state["step"] >= final  # evaluated in this poll or before
        if state["step"] in self.done:
            incoming.unlink()
            return None
        folder = step_dir(self.eval_dir, state["step"])
        folder.mkdir(parents=True, exist_ok=True)
        copy = folder / f"step-{state['step']:07d}.pt"
        os.replace(incoming, copy)
        return copy, state

    def evaluate(self, checkpoint: Path, state: dict) -> dict:
        """Run every protocol on the checkpoint copy; its record (metrics.json) once all are written."""
        from ..train.checkpoint import CHECKSUM
        from .extractors import GessExtractor

        metrics, evaluated = {}, True
        for protocol in self.protocols:
            extractor = GessExtractor(checkpoint, long_side=protocol.resize, **self.options)
            out = checkpoint.parent / protocol.name
            evaluated &= protocol.run([extractor], out, {"max_keypoints": self.options["max_keypoints"]}) == 0
            results = json.loads((out / RESULTS_FILE).read_text(encoding="utf-8"))
            metrics |= protocol_metrics(protocol, results)
            shutil.rmtree(out / CACHE_DIR, ignore_errors=True)  # features of this step's weights only
        checksum = state.get(CHECKSUM) or {}
        record = {"step": state["step"], "checkpoint_sha256": checksum.get("sha256"), "evaluated": evaluated,
                  "metrics": metrics}
        atomic_write(checkpoint.parent / METRICS_FILE, json.dumps(record, indent=1) + "\n")
        return record

    def record(self, record: dict, checkpoint: Path) -> None:
        """Log a step's metrics, keep its checkpoint as best.pt when it is the best so far, else drop the copy."""
        previous = self.best()
        self.done[record["step"]] = record
        self._log(record)
        best = self.best()
        if best is record and best is not previous:
            os.replace(checkpoint, self.eval_dir / BEST)
            atomic_write(self.eval_dir / BEST_JSON, json.dumps(
                {"step": record["step"], "metric": self.best_metric,
                 "value": record["metrics"][self.best_metric]}, indent=1) + "\n")
            print(f"labelgen eval watch: step {record['step']} is the best so far ({self.best_metric} "
                  f"{record['metrics'][self.best_metric]:.2f}): {self.eval_dir / BEST}", file=sys.stderr)
        else:
            checkpoint.unlink()
        if not record["evaluated"]:
            print(f"labelgen eval watch: step {record['step']}: no pair could be evaluated; not a best.pt "
                  "candidate", file=sys.stderr)

    def _log(self, record: dict) -> None:
        if self.board is None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                return  # the metrics are in eval/step-*/metrics.json either way
            self.board = SummaryWriter(log_dir=str(self.run_dir / "tb"), filename_suffix=".eval")
        for name, value in record["metrics"].items():
            self.board.add_scalar(f"eval/{name}", value, record["step"])
        self.board.flush()

    def poll(self) -> int:
        """Evaluate every new checkpoint; how many were evaluated."""
        evaluated = 0
        for path in self.candidates():
            taken = self.snapshot(path)
            if taken is None:
                continue
            checkpoint, state = taken
            self.record(self.evaluate(checkpoint, state), checkpoint)
            evaluated += 1
        return evaluated


def watch(run_dir: Path, protocols: list, *, best: str, extractor_options: dict, once: bool = False,
          poll_s: float = 30.0) -> int:
    """Follow RUN_DIR until its final checkpoint (step = its config's train.steps) is evaluated, or one pass with
    `once`; one watcher per run (RUN_DIR/eval/.lock)."""
    from ..files.lock import exclusive

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError("no such training run directory", path=run_dir, kind="missing_input",
                         hint="pass the folder given to labelgen train --run-dir (it exists once training has started)")
    watcher = Watcher(run_dir, protocols, best=best, extractor_options=extractor_options)
    for protocol in protocols:
        protocol.load_pairs()  # a missing manifest or image root fails now, not at the first checkpoint
    with exclusive(watcher.eval_dir, command="labelgen eval watch", option="RUN_DIR"):
        for stale in watcher.eval_dir.glob(f"{INCOMING}*"):  # a killed watcher's copy
            stale.unlink()
        watcher.load_done()
        if watcher.done:
            print(f"labelgen eval watch: {len(watcher.done)} step(s) already evaluated in {watcher.eval_dir}",
                  file=sys.stderr)
        try:
            while not watcher.final_done:
                watcher.poll()
                if once:
                    break
                if not watcher.final_done:
                    time.sleep(poll_s)
        except KeyboardInterrupt:
            print("labelgen eval watch: stopped; a restart goes on from the steps evaluated", file=sys.stderr)
            return 130
        finally:
            if watcher.board is not None:
                watcher.board.close()
    best_record = watcher.best()
    summary = {"evaluated_steps": sorted(watcher.done), "best": None if best_record is None else
               {"step": best_record["step"], best: best_record["metrics"][best],
                "checkpoint": str(watcher.eval_dir / BEST)}}
    print(json.dumps(summary))
    return 0
