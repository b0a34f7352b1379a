import errno
import json
import os

import pytest

from labelgen.engine.output_folder import RUN_FILE, config_differences, prepare_output
from labelgen.engine.run_recipe import load_run_config
from labelgen.errors import ConfigError, OutputError
from labelgen.files.atomic import write_json_atomic

PROVENANCE = {"taxonomy_hash": "t", "labelgen": "1", "spec_version": 2}


def prepare(out, *overrides, overwrite=False, provenance=PROVENANCE):
    config = load_run_config(None, ["input.kind=demo", *overrides])
    prepare_output(out, config, config.output_fingerprint(provenance), provenance, overwrite)


def test_a_refused_rerun_names_the_keys_that_differ(tmp_path):
    prepare(tmp_path)
    prepare(tmp_path, "engine.workers=7", "input.root=/elsewhere", "input.manifest=/elsewhere/m.jsonl")  # no content
    (tmp_path / "shards" / "shard-00000.h5").write_bytes(b"x")
    with pytest.raises(ConfigError) as err:
        prepare(tmp_path, "spec.eps=0.3", "output.shard_size=5", provenance={**PROVENANCE, "taxonomy_hash": "u"})
    assert "spec.eps: 0.2 -> 0.3" in err.value.message and "output.shard_size: 64 -> 5" in err.value.message
    assert 'taxonomy_hash: "t" -> "u"' in err.value.message
    prepare(tmp_path, "spec.eps=0.3", overwrite=True)
    assert not (tmp_path / "shards" / "shard-00000.h5").exists()


@pytest.mark.parametrize("label", ["shards/shard-00003.h5", "shards/shard-00003.json", "index.json"])
def test_a_folder_without_labels_takes_any_config_and_one_with_labels_does_not(tmp_path, label):
    prepare(tmp_path)
    for leftover in ("shard-00000.h5.tmp-1234", "shard-00000.part1.h5"):   # what a failed start may leave
        (tmp_path / "shards" / leftover).write_bytes(b"x")
    (tmp_path / "report.json").write_text("{}")
    prepare(tmp_path, "spec.eps=0.3")
    assert json.loads((tmp_path / RUN_FILE).read_text())["config"]["spec"]["eps"] == 0.3
    assert not (tmp_path / "report.json").exists() and list((tmp_path / "shards").iterdir()) == []
    (tmp_path / RUN_FILE).write_text("{not json")
    prepare(tmp_path)
    (tmp_path / label).write_bytes(b"x")
    with pytest.raises(ConfigError, match="spec.eps: 0.2 -> 0.3"):
        prepare(tmp_path, "spec.eps=0.3")


def test_a_different_input_kind_leads_the_differences_without_the_kinds_own_keys():
    previous = load_run_config(None, ["input.kind=demo"]).to_dict()
    current = load_run_config(None, ["input.kind=megadepth", "input.root=/data", "spec.eps=0.3"]).to_dict()
    changes = config_differences({"config": previous, "provenance": PROVENANCE},
                                 {"config": current, "provenance": PROVENANCE})
    assert changes[0] == 'input.kind: "demo" -> "megadepth"'
    assert "spec.eps: 0.2 -> 0.3" in changes and not any("not recorded" in change for change in changes)


def test_a_new_folder_s_own_files_are_left_alone(tmp_path):
    (tmp_path / "shards").mkdir()
    (tmp_path / "shards" / "mine.txt").write_text("not labelgen's")
    (tmp_path / "report.json").write_text("{}")
    prepare(tmp_path)
    assert (tmp_path / "shards" / "mine.txt").exists() and (tmp_path / "report.json").exists()


def test_differences_of_a_run_json_without_provenance():
    config = load_run_config(None, ["input.kind=demo"]).to_dict()
    changes = config_differences({"config": config}, {"config": config, "provenance": PROVENANCE})
    assert changes == ['labelgen: "(not recorded)" -> "1"', 'spec_version: "(not recorded)" -> 2',
                       'taxonomy_hash: "(not recorded)" -> "t"']


@pytest.mark.parametrize("content", ["{not json", "[" * 100_000, '{"config": {}}', "\xff\xfe"])
def test_an_unreadable_run_json_is_refused_unless_overwrite(tmp_path, content):
    prepare(tmp_path)
    (tmp_path / "shards" / "shard-00000.h5").write_bytes(b"x")
    (tmp_path / RUN_FILE).write_text(content, encoding="latin-1")
    with pytest.raises(OutputError) as err:
        prepare(tmp_path)
    assert err.value.kind == "bad_run_file" and "--overwrite" in err.value.hint
    prepare(tmp_path, overwrite=True)
    assert "fingerprint" in json.loads((tmp_path / RUN_FILE).read_text())


def test_a_full_disk_leaves_no_temp_file(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OutputError) as err:
        prepare(tmp_path)
    assert err.value.kind == "disk_full" and str(tmp_path) in err.value.hint
    assert os.listdir(tmp_path) == ["shards"]
    with pytest.raises(OSError):
        write_json_atomic(tmp_path / "x.json", {})
    assert sorted(os.listdir(tmp_path)) == ["shards"]
