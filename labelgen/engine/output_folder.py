"""The output folder of `labelgen run`: the check that old outputs there were made the same way (naming the
config keys that differ), the start-up writes and the teacher cache's write check, OSErrors on the way turned
into an OutputError naming the folder (labelgen.files.writing). Its lock is labelgen.files.lock's."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from ..errors import ConfigError, OutputError
from ..files.atomic import write_json_atomic
from ..files.writing import writing_into
from ..output_layout import (
    INDEX_FILE,
    PAIRS_FILE,
    REPORT_FILE,
    REPORT_HTML_FILE,
    RUN_FILE,
    SHARD_OR_MARKER,
    SHARDS_DIR,
)
from ..spec import SPEC_VERSION
from .ownership import remove_temp_files
from .run_recipe import RunConfig, fingerprinted

OUTPUTS = (SHARDS_DIR, INDEX_FILE, PAIRS_FILE, REPORT_FILE, REPORT_HTML_FILE)   # what a changed config clears
MAX_LISTED = 8
NOT_RECORDED = "(not recorded)"


def check_teacher_cache(folder) -> None:
    """A --teacher-cache (teachers.cache) must be a folder this process can write, created if absent: checked
    with a temp file before any worker starts, so a read-only one or a file fails the run at once naming it."""
    folder = Path(folder)
    with writing_into(folder, "checking that it can be written", option="--teacher-cache", what="the teacher cache",
                      rerun="rerun"):
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".labelgen-write-check-"):
            pass


def _read_previous(run_file: Path) -> tuple[dict | None, str | None]:
    """(run.json's content, None), (None, None) when there is none, or (None, why it is unreadable)."""
    if not os.path.lexists(run_file):
        return None, None
    try:
        document = json.loads(run_file.read_text(encoding="utf-8"))
    except RecursionError:
        return None, "nested too deeply to parse"
    except (OSError, ValueError) as err:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        return None, str(err)
    if not isinstance(document, dict) or not isinstance(document.get("fingerprint"), str):
        return None, "it holds no fingerprint"
    return document, None


def _flatten(tree, prefix: str = "") -> dict:
    if not isinstance(tree, dict):
        return {prefix: tree}
    flat = {}
    for key, value in tree.items():
        flat.update(_flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return flat


def config_differences(previous: dict, current: dict) -> list[str]:
    """'key: old -> new' for every fingerprinted key (labelgen.engine.run_recipe.fingerprinted) that differs between
    a previous run.json and the current one (both as written by prepare_output). A changed input.kind comes
    first and stands for the input keys only one of the two kinds has."""
    old = _flatten(fingerprinted(previous.get("config") or {}, previous.get("provenance") or {}))
    new = _flatten(fingerprinted(current["config"], current["provenance"]))
    kind_changed = "input.kind" in old and old.get("input.kind") != new.get("input.kind")
    keys = sorted(set(old) | set(new), key=lambda key: (key != "input.kind", key))
    return [f"{key}: {json.dumps(old.get(key, NOT_RECORDED))} -> {json.dumps(new.get(key, NOT_RECORDED))}"
            for key in keys if old.get(key, NOT_RECORDED) != new.get(key, NOT_RECORDED)
            and not (kind_changed and key.startswith("input.") and (key not in old or key not in new))]


def holds_labels(out_dir: Path) -> bool:
    """Whether out_dir holds anything a run labelled: a shard, a shard's marker or index.json (a run that
    failed before its first shard leaves none, and its folder then takes any configuration)."""
    return (out_dir / INDEX_FILE).exists() or any(SHARD_OR_MARKER.fullmatch(path.name)
                                                  for path in (out_dir / SHARDS_DIR).glob("shard-*"))


def _clear(out_dir: Path) -> None:
    for name in OUTPUTS:
        target = out_dir / name
        shutil.rmtree(target) if target.is_dir() else target.unlink(missing_ok=True)


def prepare_output(out_dir: Path, config: RunConfig, fingerprint: str, provenance: dict, overwrite: bool) -> None:
    """Refuse to mix a different config into old outputs (naming what differs); clear them with overwrite;
    drop stale temp files; write OUT/run.json. A folder that holds no label takes any config (its run.json
    may be that of a run that failed at the start). OSErrors become OutputError."""
    run_file = out_dir / RUN_FILE
    current = {"fingerprint": fingerprint, "config": config.to_dict(), "provenance": provenance}
    labelled = holds_labels(out_dir)
    previous, unreadable = _read_previous(run_file) if labelled else (None, None)
    failed_start = not labelled and os.path.lexists(run_file)   # its leftovers go, whatever its config
    old_spec = (previous or {}).get("config", {}).get("spec", {}).get("version", 1)
    if previous is not None and old_spec != SPEC_VERSION and not overwrite:
        raise ConfigError(f"this output folder was made with label spec version {old_spec}; this labelgen "
                          f"writes version {SPEC_VERSION}, whose labels differ (pixel-centre intrinsics on "
                          "resized grids, vehicles dynamic; docs/labels.md 'Changes from version 1'), so "
                          "it cannot be resumed", path=out_dir, kind="spec_version",
                          hint="relabel into a new --out, or pass --overwrite to replace it")
    if unreadable and not overwrite:
        raise OutputError(f"{RUN_FILE} is unreadable ({unreadable}), so the outputs here cannot be matched to a "
                          "configuration", path=run_file, kind="bad_run_file",
                          hint="pass --overwrite to replace this folder's outputs, or choose another --out")
    differs = previous is not None and previous["fingerprint"] != fingerprint
    if differs and not overwrite:
        changes = config_differences(previous, current)
        listed = "; ".join(changes[:MAX_LISTED]) + (f"; and {len(changes) - MAX_LISTED} more"
                                                    if len(changes) > MAX_LISTED else "")
        raise ConfigError("this output folder holds a run made with a different configuration, taxonomy or "
                          f"labelgen version ({listed or 'an older labelgen recorded no details'})", path=out_dir,
                          hint="use the same recipe and --set values to resume, another --out, or --overwrite")
    with writing_into(out_dir, "preparing it for this run"):
        if unreadable or differs or failed_start or (previous is not None and overwrite):
            _clear(out_dir)
        (out_dir / SHARDS_DIR).mkdir(parents=True, exist_ok=True)
        remove_temp_files(out_dir)
        write_json_atomic(run_file, current)
