import base64
import re
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from labelgen.errors import InputError, SchemaError
from labelgen.report.html import write_report
from labelgen.shards.index import write_dataset

from .conftest import run_report, write_run_report

DATA_URI = re.compile(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"')


def _page(out_dir, **kwargs) -> str:
    path = write_report(out_dir, **kwargs)
    assert path == out_dir / "report.html"
    return path.read_text(encoding="utf-8")


def _pngs(page: str) -> list[np.ndarray]:
    images = [cv2.imdecode(np.frombuffer(base64.b64decode(b64), np.uint8), cv2.IMREAD_COLOR)
              for b64 in DATA_URI.findall(page)]
    assert all(image is not None and image.std() > 5 for image in images)
    return images


def test_report_lists_injected_failure_escaped_and_unmapped_names(dataset_dir):
    write_run_report(dataset_dir, run_report())
    page = _page(dataset_dir, preview_rows=1)
    # the failure row, with HTML in its fields escaped rather than interpreted
    assert "scene/bad" in page and "truncated_h5" in page and "re-download it" in page
    assert "/data/depths/bad&lt;1&gt;.h5" in page
    assert "file ends early &amp; &lt;b&gt;unreadable&lt;/b&gt;" in page and "<b>unreadable" not in page
    assert "scene/gone" in page and "missing_image" in page  # index problems
    assert re.search(r"<td>flying saucer</td><td[^>]*>321</td>", page)
    assert page.index("flying saucer") < page.index("mystery-merged")  # most pixels first
    assert "0.75 samples/s" in page and "12.3 kB" in page and "synchronous" in page
    # class chart and stability histogram (inline SVG), one preview row of PNG cells
    assert page.count("<svg") == 2 and page.count('<th class="name">') == 1 and len(_pngs(page)) >= 5


def test_page_is_self_contained(dataset_dir):
    write_run_report(dataset_dir, run_report())
    page = _page(dataset_dir, preview_rows=1)
    assert "<script" not in page.lower()
    assert "http://" not in page and "https://" not in page
    sources = re.findall(r'(?:src|href)="([^"]*)"', page)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)


def test_older_report_with_few_fields_and_no_failures(dataset_dir):
    write_run_report(dataset_dir, {"samples_total": 3, "failures": []})
    page = _page(dataset_dir, preview_rows=1)
    assert "No sample failed." in page
    assert "Class pixel counts were not recorded" in page
    assert "stability histogram was not recorded" in page
    assert "Unmapped names were not recorded" in page
    # written count, shards and spec fall back to index.json
    assert re.search(r"<th>samples written</th><td[^>]*>3</td>", page)
    assert re.search(r"<th>shards</th><td[^>]*>2</td>", page)
    assert "<th>gamma</th>" in page


def test_run_without_report_json_uses_the_index(dataset_dir):
    page = _page(dataset_dir, preview_rows=1)
    assert "wrote no report.json" in page
    assert "Failures were not recorded" in page
    assert "<svg" not in page and page.count('<th class="name">') == 1 and len(_pngs(page)) >= 5  # the preview


def test_zero_samples_written(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    write_dataset(out, [])
    failures = [dict(run_report()["failures"][0], name=f"s/{k}") for k in range(2)]
    write_run_report(out, run_report(samples_total=2, samples_written=0, samples_failed=2, num_shards=0,
                                     failures=failures, class_pixels={}, unmapped={},
                                     stability_histogram={"edges": [], "counts": []}))
    page = _page(out)
    assert "nothing to preview" in page
    assert "2 sample(s) failed" in page and "s/0" in page and "s/1" in page
    assert "Every category name was found" in page
    assert _pngs(page) == []


def test_report_without_a_finished_index(tmp_path):
    write_run_report(tmp_path, run_report())
    page = _page(tmp_path)
    assert "could not be opened" in page and "no index.json" in page
    assert "scene/bad" in page


def test_not_a_run_folder_and_corrupt_report_are_clear_errors(tmp_path):
    with pytest.raises(InputError) as err:
        write_report(tmp_path)
    assert err.value.kind == "not_a_run"
    (tmp_path / "report.json").write_text("{not json")
    with pytest.raises(SchemaError) as err:
        write_report(tmp_path)
    assert err.value.kind == "bad_report"
    assert not (tmp_path / "report.html").exists()


# ---- headless Chromium (Debian package `chromium`; .ci/run installs it) ----

CHROMIUM = next((shutil.which(name) for name in ("chromium", "chromium-browser", "google-chrome",
                                                  "chromium-headless-shell") if shutil.which(name)), None)
# Chromium logs every console message of the page as "...:INFO:CONSOLE(...)] "text", source: ..."
CONSOLE_LINE = re.compile(r"CONSOLE|Uncaught", re.IGNORECASE)


def render_in_chromium(page_path, tmp_path) -> tuple[list[str], np.ndarray]:
    """Load a file in headless Chromium; return its console lines and the screenshot (H, W, 3) BGR."""
    shot = tmp_path / "screenshot.png"
    command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
               "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", "--hide-scrollbars",
               "--window-size=1400,2400", f"--screenshot={shot}", "--enable-logging=stderr", "--v=0",
               page_path.resolve().as_uri()]
    done = subprocess.run(command, check=False, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    console = [line for line in done.stderr.splitlines() if CONSOLE_LINE.search(line)]
    return console, cv2.imread(str(shot))


@pytest.mark.browser
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary on PATH (apt-get install chromium)")
def test_report_renders_in_headless_chromium_without_console_errors(dataset_dir, tmp_path):
    write_run_report(dataset_dir, run_report())
    console, shot = render_in_chromium(write_report(dataset_dir, preview_rows=1), tmp_path)
    assert console == []
    assert shot is not None and shot.shape[:2] == (2400, 1400)
    assert shot.std() > 20  # text, tables and plots, not a blank page
    assert (shot < 200).any(axis=-1).mean() > 0.02


@pytest.mark.browser
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary on PATH (apt-get install chromium)")
def test_console_check_catches_a_broken_page(tmp_path):
    broken = tmp_path / "broken.html"
    broken.write_text("<html><body><p>x</p><script>missingFunction();</script></body></html>")
    console, _ = render_in_chromium(broken, tmp_path)
    assert any("Uncaught ReferenceError" in line for line in console), console
