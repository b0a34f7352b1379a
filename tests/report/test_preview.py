import io
import json

import cv2
import numpy as np
import pytest
from PIL import Image

from labelgen.errors import InputError
from labelgen.fields import STABILITY_VALID
from labelgen.report.preview import (
    COLUMN_INCHES,
    DPI,
    LEGEND_INCHES,
    ROW_INCHES,
    choose_indices,
    downsample,
    render_preview,
    write_preview,
)
from labelgen.shards.index import write_dataset
from labelgen.shards.reader import open_dataset

from .conftest import make_sample

BASE_TITLES = ["image", "reliability", "normals", "stability s*", "|V*|"]


def _read_contract(sample: dict) -> dict:
    """The derived keys a reader adds (semantic_weight, sn_vector, sn_valid) with the default weights."""
    weights = np.zeros(256, np.float32)
    weights[:4] = (0.1, 1.0, 0.1, 0.5)
    sn_valid = sample["normal_valid"] & (sample["semantic"] != 255)
    sn_vector = sample["normal"] * np.where(sn_valid, weights[sample["semantic"]], 0)[..., None]
    return {**sample, "sn_vector": sn_vector, "sn_valid": sn_valid}


def test_downsample_halves_maps_by_nearest_and_scales_keypoints():
    sample = _read_contract(make_sample("a", keypoints=True))
    small = downsample(sample, max_side=24)
    assert small["image"].shape == (16, 24, 3)
    assert small["semantic"].shape == small[STABILITY_VALID].shape == (16, 24)
    assert set(np.unique(small["semantic"])) == {0, 1, 2, 3, 255}
    assert small["normal_valid"].dtype == bool
    order = np.argsort(-sample["keypoint_scores"], kind="stable")
    np.testing.assert_allclose(small["keypoints"], sample["keypoints"][order] * 0.5, rtol=1e-6)
    # |V*| = class weight where sn_valid
    expected = {0: 0.1, 1: 1.0, 2: 0.1, 3: 0.5}
    for class_id, weight in expected.items():
        inside = (small["semantic"] == class_id) & small["sn_valid"]
        np.testing.assert_allclose(small["sn_norm"][inside], weight, rtol=1e-6)


def test_small_samples_are_not_resampled():
    sample = _read_contract(make_sample("a"))
    small = downsample(sample)
    assert small["image"] is sample["image"]
    np.testing.assert_array_equal(small["stability"], sample["stability"])


def test_figure_has_titled_columns_name_rows_and_class_legend():
    samples = [_read_contract(make_sample("s/0")), _read_contract(make_sample("s/1", keypoints=True))]
    fig = render_preview(samples)
    assert fig.preview_layout["rows"] == ["s/0", "s/1"]
    assert fig.preview_layout["columns"] == BASE_TITLES + ["keypoints"]
    titled = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titled == BASE_TITLES + ["keypoints"]
    names = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel() in ("s/0", "s/1")]
    assert names == ["s/0", "s/1"]
    classes, normals = fig.legends
    assert [t.get_text() for t in classes.get_texts()] == ["volatile", "stable", "dynamic", "short_term", "ignore"]
    assert [t.get_text() for t in normals.get_texts()] == ["right", "left", "up", "down", "facing the camera"]
    # 2 rows x 6 image axes, a colour bar for stability and |V*| in each row, one for the row with keypoints
    assert len(fig.axes) == 2 * 6 + 2 * 2 + 1
    assert tuple(fig.get_size_inches()) == pytest.approx((6 * COLUMN_INCHES, 2 * ROW_INCHES + LEGEND_INCHES))


def test_keypoints_are_coloured_on_the_one_scale_with_its_colour_bar():
    from labelgen.report.colours import KEYPOINT_SCALE, keypoint_positions

    sample = _read_contract(make_sample("s/1", keypoints=True))
    sample["keypoint_scores"] = sample["keypoint_scores"] * 10.0   # stored scores are any range
    fig = render_preview([sample])
    points = next(c for ax in fig.axes for c in ax.collections if c.get_array() is not None)
    order = np.argsort(-sample["keypoint_scores"], kind="stable")   # drawn strongest first
    np.testing.assert_allclose(points.get_array(), keypoint_positions(sample["keypoint_scores"][order]))
    assert (points.norm.vmin, points.norm.vmax) == (0.0, 1.0)
    bar = next(ax for ax in fig.axes if ax.get_ylabel() == KEYPOINT_SCALE)
    assert [t.get_text() for t in bar.get_yticklabels()] == ["1/100", "1/10", "1"]


def test_keypoint_column_only_when_some_sample_stores_keypoints():
    fig = render_preview([_read_contract(make_sample("s/0"))])
    assert fig.preview_layout["columns"] == BASE_TITLES


def test_preview_png_height_grows_with_rows(dataset_dir, tmp_path):
    heights = {}
    for n in (1, 3):
        path = write_preview(dataset_dir, tmp_path / f"p{n}.png", n=n)
        png = cv2.imread(str(path))
        heights[n] = png.shape[0]
        meta = json.loads(Image.open(io.BytesIO(path.read_bytes())).text["Description"])
        assert len(meta["rows"]) == n
        assert png.shape[1] == round(len(meta["columns"]) * COLUMN_INCHES * DPI)
        assert png.shape[0] == round((n * ROW_INCHES + LEGEND_INCHES) * DPI)
        assert png.std() > 10  # drawn, not blank
    assert heights[3] - heights[1] == round(2 * ROW_INCHES * DPI)


def test_named_samples_keep_their_order(dataset_dir, tmp_path):
    path = write_preview(dataset_dir, tmp_path / "named.png", names=["scene/02", "scene/00"])
    meta = json.loads(Image.open(path).text["Description"])
    assert meta["rows"] == ["scene/02", "scene/00"]
    assert "keypoints" not in meta["columns"]  # neither shown sample stores keypoints


def test_choose_indices_is_seeded_sorted_and_capped(dataset_dir):
    dataset = open_dataset(dataset_dir)
    assert choose_indices(dataset, 2, seed=5) == choose_indices(dataset, 2, seed=5)
    picked = choose_indices(dataset, 2, seed=5)
    assert picked == sorted(picked) and len(set(picked)) == 2
    assert choose_indices(dataset, 50) == [0, 1, 2]
    with pytest.raises(InputError) as err:
        choose_indices(dataset, names=["scene/00", "scene/nope"])
    assert err.value.kind == "unknown_sample" and "scene/nope" in str(err.value)
    with pytest.raises(InputError):
        choose_indices(dataset, 0)


def test_nothing_to_preview_is_a_clear_error(tmp_path):
    with pytest.raises(InputError):
        render_preview([])
    (tmp_path / "empty").mkdir()
    write_dataset(tmp_path / "empty", [])
    with pytest.raises(InputError) as err:
        write_preview(tmp_path / "empty", tmp_path / "p.png")
    assert err.value.kind == "empty_dataset"
    assert not (tmp_path / "p.png").exists()
