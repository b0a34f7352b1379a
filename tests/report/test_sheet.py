import base64
import re

import cv2
import numpy as np

from labelgen.fields import STABILITY_VALID, Field, register_field, unregister_field
from labelgen.report.colours import CLASS_COLOURS, INVALID_GREY, heat_lut
from labelgen.report.plots import class_fraction_svg, stability_histogram_svg
from labelgen.report.sheet import contact_sheet, sheet_row

from .conftest import make_sample
from .test_preview import BASE_TITLES, _read_contract

ROW = re.compile(r'<tr><th class="name">(.*?)</th>(.*?)</tr>')
CELL = re.compile(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)" alt="([^"]*)"')


def _table(page: str) -> dict[str, dict[str, np.ndarray]]:
    """name -> column title -> RGB cell, from the sheet's HTML."""
    rows = {}
    for name, cells in ROW.findall(page):
        rows[name] = {alt.split(" of ")[0]: cv2.imdecode(np.frombuffer(base64.b64decode(b64), np.uint8),
                                                         cv2.IMREAD_COLOR)[..., ::-1] for b64, alt in CELL.findall(cells)}
    return rows


def test_sheet_has_a_row_per_sample_and_the_preview_columns():
    samples = [_read_contract(make_sample(f"s/{k}", k, keypoints=k == 1)) for k in range(2)]
    page = contact_sheet([sheet_row(s) for s in samples])
    table = _table(page)
    assert list(table) == ["s/0", "s/1"]
    assert all(list(cells) == [*BASE_TITLES, "keypoints"] for cells in table.values())
    assert re.findall(r"<th>(.*?)</th>", page)[:7] == ["", *BASE_TITLES, "keypoints"]
    assert list(_table(contact_sheet([sheet_row(samples[0])]))["s/0"]) == BASE_TITLES   # no keypoints stored: no column


def test_cells_show_the_label_values_in_fixed_colours():
    sample = _read_contract(make_sample("s/0"))
    cells = _table(contact_sheet([sheet_row(sample)]))["s/0"]
    np.testing.assert_array_equal(cells["image"], sample["image"])   # small samples are not resampled
    for class_id, rgb in CLASS_COLOURS.items():
        np.testing.assert_array_equal(cells["reliability"][sample["semantic"] == class_id],
                                      np.broadcast_to(rgb, ((sample["semantic"] == class_id).sum(), 3)))
    stability = cells["stability s*"]
    assert (stability[~sample[STABILITY_VALID]] == INVALID_GREY).all()
    column = sample["stability"][5, 10]  # the ramp's value at one valid pixel
    np.testing.assert_array_equal(stability[5, 10], heat_lut("viridis")[round(column * 255)])


def test_charts_are_inline_svg_scaled_to_the_data():
    svg = class_fraction_svg({"volatile": 1, "stable": 3, "dynamic": 0, "short_term": 0, "ignore": 0})
    widths = [float(w) for w in re.findall(r'<rect [^>]*width="([0-9.]+)"', svg)]
    assert widths[1] == 3 * widths[0] > 0 and widths[2:] == [0, 0, 0] and "75.0 %" in svg
    histogram = stability_histogram_svg(np.linspace(0, 1, 5), [0, 1, 2, 4])
    heights = [float(h) for h in re.findall(r'<rect [^>]*height="([0-9.]+)"', histogram)]
    assert heights == [0, heights[3] / 4, heights[3] / 2, heights[3]] and "http" not in svg + histogram


def test_a_registered_field_with_a_preview_gets_its_column():
    field = Field("ramp", "float32", "H x W", preview=("ramp", "unit"))
    register_field(field)
    try:
        sample = _read_contract(make_sample("s/0"))
        sample["ramp"] = sample["stability"]
        cells = _table(contact_sheet([sheet_row(sample)]))["s/0"]
    finally:
        unregister_field("ramp")
    assert list(cells) == [*BASE_TITLES, "ramp"]
    np.testing.assert_array_equal(cells["ramp"][5, 10], heat_lut("viridis")[round(sample["ramp"][5, 10] * 255)])


def test_keypoints_use_the_preview_s_scale_and_the_legend_shows_it():
    from labelgen.report.colours import KEYPOINT_MAP, keypoint_positions, normal_key

    sample = _read_contract(make_sample("s/1", keypoints=True))
    sample["keypoints"] = np.float32([[10, 10], [30, 20]])
    sample["keypoint_scores"] = np.float32([10.8, 1.08])   # the highest, a tenth of it
    page = contact_sheet([sheet_row(sample)])
    cell = _table(page)["s/1"]["keypoints"]
    for (x, y), position in zip(sample["keypoints"], keypoint_positions(sample["keypoint_scores"])):
        np.testing.assert_allclose(cell[int(y), int(x)], heat_lut(KEYPOINT_MAP)[round(position * 255)], atol=2)
    assert "keypoints, score / the sample&#x27;s highest (log): 1/100" in page
    assert all(name in page for name, _ in normal_key())
    assert "keypoints, score" not in contact_sheet([sheet_row(_read_contract(make_sample("s/0")))])
