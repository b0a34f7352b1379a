"""The settings history of a run directory. RUN/config.yaml is the latest config (what --resume starts from);
RUN/configs/segment-NNNNNNN.yaml records each segment of steps trained with one set of settings: the step it
starts after, the --data it trained on and its whole config. A --resume whose settings differ from those of the
steps before it says what changed and starts a new segment; one with the same settings continues the last."""
from __future__ import annotations

import sys
from pathlib import Path

import yaml

from ..errors import InputError
from .files import remove_file, replace_atomically

SEGMENTS_DIR = "configs"
NOT_RECORDED = "(not recorded)"


def segment_path(run_dir: Path, start_step: int) -> Path:
    return Path(run_dir) / SEGMENTS_DIR / f"segment-{start_step:07d}.yaml"


def read_segments(run_dir: Path) -> list[dict]:
    """Every segment record {"start_step", "data", "config"} of the run, in step order."""
    segments = []
    for path in sorted((Path(run_dir) / SEGMENTS_DIR).glob("segment-*.yaml")):
        try:
            record = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, ValueError, yaml.YAMLError) as err:
            raise InputError(f"cannot read the segment record: {err}", path=path, kind="bad_run_dir",
                             hint="delete it (that segment's settings are then not recorded)") from None
        if not (isinstance(record, dict) and isinstance(record.get("start_step"), int)
                and isinstance(record.get("config"), dict)):
            raise InputError("not a segment record (start_step, data, config)", path=path, kind="bad_run_dir",
                             hint="delete it (that segment's settings are then not recorded)")
        segments.append({**record, "path": path})
    return sorted(segments, key=lambda record: record["start_step"])


def _flatten(tree: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        flat.update(_flatten(value, name) if isinstance(value, dict) else {name: value})
    return flat


def settings_differences(before: dict, now: dict) -> list[str]:
    """'key: before -> now' for every setting outside model.* that differs between two configs (as dicts)."""
    old, new = _flatten(before), _flatten(now)
    return [f"{key}: {old.get(key, NOT_RECORDED)!r} -> {new.get(key, NOT_RECORDED)!r}"
            for key in sorted(set(old) | set(new))
            if not key.startswith("model.") and old.get(key, NOT_RECORDED) != new.get(key, NOT_RECORDED)]


def _write(path: Path, document: dict) -> None:
    text = yaml.safe_dump(document, sort_keys=False).encode()
    replace_atomically(path, lambda handle: handle.write(text), f"writing {path.name}")


def _changes(last: dict, config: dict, data_text: str) -> list[str]:
    """What differs between the last segment's settings and data and these."""
    changed = settings_differences(last["config"], config)
    before = last.get("data", NOT_RECORDED)
    if data_text != before and NOT_RECORDED not in (data_text, before):
        changed.append(f"--data: {before} -> {data_text}")
    return changed


def record_settings(run_dir: Path, step: int, config: dict, data: Path | None, checkpoint_config: dict | None) -> None:
    """Write RUN/config.yaml and the segment record of training from `step` on. checkpoint_config: the config in
    the checkpoint a --resume continues from (None for a new run). Segments starting at `step` or later are
    dropped (none of their steps survive: training goes on from the checkpoint at `step`); a resume whose
    settings differ from the last remaining segment's prints what changed and starts a new segment."""
    run_dir = Path(run_dir)
    data_text = str(Path(data).absolute()) if data is not None else NOT_RECORDED
    segments = read_segments(run_dir)
    earlier = [record for record in segments if checkpoint_config is not None and record["start_step"] < step]
    for record in segments:
        if record not in earlier:
            remove_file(record["path"], "dropping a segment record none of whose steps survive")
    if checkpoint_config is not None and not earlier:  # a run from before segment records: its checkpoint's
        _write(segment_path(run_dir, 0), {"start_step": 0, "data": NOT_RECORDED, "config": checkpoint_config})
        earlier = read_segments(run_dir)
    changed = _changes(earlier[-1], config, data_text) if earlier else []
    if changed:
        print(f"labelgen train: --resume at step {step} with changed settings ({'; '.join(changed)}); the "
              f"steps before ran with those of {earlier[-1]['path']}, kept there; config.yaml and "
              f"{segment_path(run_dir, step).relative_to(run_dir)} now hold the new ones", file=sys.stderr)
    if not earlier or changed:
        _write(segment_path(run_dir, step), {"start_step": step, "data": data_text, "config": config})
    _write(run_dir / "config.yaml", config)
