import json

import cv2
from PIL import Image

from labelgen.cli import main

from .conftest import run_report, write_run_report


def test_preview_command_writes_the_named_rows(dataset_dir, tmp_path, capsys):
    target = tmp_path / "sheets" / "preview.png"
    assert main(["preview", str(dataset_dir), "--names", "scene/01, scene/00", "-o", str(target)]) == 0
    assert str(target) in capsys.readouterr().out
    assert json.loads(Image.open(target).text["Description"])["rows"] == ["scene/01", "scene/00"]
    assert cv2.imread(str(target)) is not None


def test_preview_command_reports_unknown_names_and_bad_n(dataset_dir, tmp_path, capsys):
    assert main(["preview", str(dataset_dir), "--names", "scene/zz", "-o", str(tmp_path / "p.png")]) == 2
    assert "scene/zz" in capsys.readouterr().err
    assert main(["preview", str(dataset_dir), "-n", "0", "-o", str(tmp_path / "p.png")]) == 2
    assert not (tmp_path / "p.png").exists()


def test_report_command_rewrites_report_html(dataset_dir, capsys):
    write_run_report(dataset_dir, run_report())
    assert main(["report", str(dataset_dir)]) == 0
    assert "scene/bad" in (dataset_dir / "report.html").read_text()


def test_report_command_on_an_empty_folder_is_an_error(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "not a labelgen output folder" in capsys.readouterr().err


def test_report_timings_are_in_words_and_add_up(dataset_dir, capsys):
    import re

    timings = {"index_s": 5.19, "start_up_s": 45.34, "labelling_s": 1.2, "wall_s": 46.76, "load_s": 1.0,
               "label_s": 2.0, "write_s": 0.5}
    write_run_report(dataset_dir, run_report(timings=timings))
    assert main(["report", str(dataset_dir)]) == 0
    page = (dataset_dir / "report.html").read_text()
    section = page[page.index("<h3>Timings</h3>"):page.index("<h2>Failures</h2>")]
    assert "_s<" not in section   # no raw report.json keys
    rows = dict(re.findall(r"<tr><th>([^<]+)</th><td class=\"num\">([0-9.]+) s</td></tr>", section))
    assert rows["waiting for the workers after indexing"] == "40.15"
    phases = [float(rows[label]) for label in rows if not label.startswith(("run wall", "reading", "computing",
                                                                            "encoding"))]
    assert len(phases) == 4 and abs(sum(phases) - float(rows["run wall time (before index.json and the report)"])) < 0.02
    assert "ready 45.34 s after the start, 5.19 s of it during indexing" in section


def test_preview_and_report_carry_the_keypoint_scale_and_the_normals_key(dataset_dir, tmp_path):
    from labelgen.report.colours import KEYPOINT_SCALE

    target = tmp_path / "preview.png"
    assert main(["preview", str(dataset_dir), "--names", "scene/01", "-o", str(target)]) == 0
    layout = json.loads(Image.open(target).text["Description"])
    assert layout["keypoint_scale"] == KEYPOINT_SCALE
    assert layout["normals_key"] == ["right", "left", "up", "down", "facing the camera"]
    write_run_report(dataset_dir, run_report())
    assert main(["report", str(dataset_dir)]) == 0
    page = (dataset_dir / "report.html").read_text()
    assert "keypoints, score / the sample&#x27;s highest (log): 1/100" in page
    assert "normals, the way each faces:" in page
