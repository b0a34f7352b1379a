import warnings

import cv2
import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.eval.extractors import OpenCVExtractor
from labelgen.eval.features import FeatureSource
from labelgen.eval.homography import (
    EXCLUDED_SEQUENCES,
    HomographyProtocol,
    list_sequences,
    load_homography_pairs,
    native_keypoints,
    read_homography,
)
from labelgen.ops.camera import Camera

from ..optional import POSELIB


def _evaluate(tmp_path, root, kind="sift", **settings):
    protocol = HomographyProtocol(root, progress=False, **settings)
    pairs = protocol.load_pairs()
    items = [item for pair in pairs for item in pair.items]
    extractor = OpenCVExtractor(kind, max_keypoints=1024, long_side=None)
    source = FeatureSource(extractor, items, tmp_path / "cache", progress=False)
    return protocol.evaluate(pairs, source)


def test_excluded_sequences_are_skipped_by_name(hpatches):
    assert {"v_talent", "i_dc"} <= set(EXCLUDED_SEQUENCES) and len(EXCLUDED_SEQUENCES) == 8
    assert list_sequences(hpatches) == ["i_lamp", "i_wall", "v_bird", "v_yard"]
    assert len(load_homography_pairs(hpatches)) == 4 * 5


def test_sift_matches_known_homographies(hpatches, tmp_path):
    result = _evaluate(tmp_path, hpatches)
    assert result["sequences"] == 4 and result["i"]["sequences"] == 2 and result["v"]["sequences"] == 2
    assert result["mma"]["3"] > 85 and result["v"]["mma"]["3"] > 80 and result["i"]["mma"]["3"] > 90
    assert list(result["mma"]) == [str(t) for t in range(1, 11)]
    assert all(np.diff([result["mma"][str(t)] for t in range(1, 11)]) >= 0)
    assert result["auc@5"] > 80 and result["auc@1"] <= result["auc@3"] <= result["auc@5"]
    overall = np.mean([row["accuracy"]["3"] for s in result["per_sequence"] for row in s["pairs"]])
    assert result["mma"]["3"] == pytest.approx(100 * overall)
    assert (result["i"]["mma"]["3"] + result["v"]["mma"]["3"]) / 2 == pytest.approx(result["mma"]["3"])
    assert [s["split"] for s in result["per_sequence"]] == ["i", "i", "v", "v"]


def test_a_wrong_homography_gives_low_accuracy(hpatches, tmp_path):
    root = tmp_path / "hp"
    (root / "v_bird").mkdir(parents=True)
    for path in (hpatches / "v_bird").iterdir():
        (root / "v_bird" / path.name).write_bytes(path.read_bytes())
    H = read_homography(root / "v_bird" / "H_1_2")
    np.savetxt(root / "v_bird" / "H_1_2", np.array([[1, 0, 15.0], [0, 1, 0], [0, 0, 1]]) @ H)
    rows = _evaluate(tmp_path, root)["per_sequence"][0]["pairs"]
    assert rows[0]["accuracy"]["3"] < 0.05 and rows[0]["corner_error_px"] > 10
    assert rows[1]["accuracy"]["3"] > 0.7 and rows[1]["corner_error_px"] < 3


def test_missing_files_are_failures_and_the_eval_goes_on(hpatches, tmp_path):
    root = tmp_path / "hp"
    (root / "i_lamp").mkdir(parents=True)
    for path in (hpatches / "i_lamp").iterdir():
        (root / "i_lamp" / path.name).write_bytes(path.read_bytes())
    (root / "i_lamp" / "H_1_3").unlink()
    (root / "i_lamp" / "H_1_4").write_text("1 0 0\n0 1\n")
    (root / "i_lamp" / "5.ppm").write_bytes(b"P6 garbage")
    rows = _evaluate(tmp_path, root)["per_sequence"][0]["pairs"]
    kinds = [row["failure"] and row["failure"]["kind"] for row in rows]
    assert kinds == [None, "missing_homography", "bad_homography", "unreadable_image", None]
    assert rows[1]["failure"]["path"].endswith("H_1_3") and rows[1]["corner_error_px"] == np.inf
    assert rows[1]["accuracy"]["1"] == 0.0


@pytest.mark.parametrize("text, words", [
    ("", "an empty file"), ("1 0 0 0\n0 1 0 0\n", "2 line(s) of 4 number(s)"), ("1 0 0 0 1 0 0 0 1\n", "1 line(s) of 9"),
    ("nan 0 0\n0 1 0\n0 0 1\n", "NaN or infinite"), ("1 2 3\n2 4 6\n0 0 1\n", "singular"),
    ("1,0,0\n0,1,0\n0,0,1\n", "not a numeric 3x3 matrix"),
])
def test_a_bad_homography_file_says_what_is_wrong_with_it(tmp_path, text, words):
    """An empty H file made numpy print a UserWarning with its source line; a NaN one was reported as
    'got shape (3, 3)', the shape expected."""
    path = tmp_path / "H_1_2"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError) as err:
            read_homography(path)
    assert err.value.kind == "bad_homography" and words in str(err.value) and "(3, 3)" not in str(err.value)


def test_png_sequences_are_read_and_a_missing_image_names_the_hpatches_layout(hpatches, tmp_path):
    """HPatches converted to .png (a lossless copy) gave every pair missing_image on 1.ppm, with a hint about a
    manifest."""
    root = tmp_path / "hp"
    for sequence in ("i_lamp", "v_bird"):
        (root / sequence).mkdir(parents=True)
        for path in (hpatches / sequence).iterdir():
            if path.suffix == ".ppm":
                cv2.imwrite(str(root / sequence / f"{path.stem}.png"), cv2.imread(str(path)))
            else:
                (root / sequence / path.name).write_bytes(path.read_bytes())
    (root / "v_bird" / "4.png").unlink()
    reference = _evaluate(tmp_path / "ppm", hpatches)["per_sequence"][0]
    sequences = _evaluate(tmp_path / "png", root)["per_sequence"]
    assert sequences[0]["mma"] == reference["mma"] and all(row["failure"] is None for row in sequences[0]["pairs"])
    failure = sequences[1]["pairs"][2]["failure"]
    assert failure["kind"] == "missing_image" and failure["path"].endswith("v_bird/4.ppm")
    assert "1.ppm .. 6.ppm" in failure["hint"] and "manifest" not in failure["hint"]


def test_bad_roots_are_typed_errors(tmp_path):
    with pytest.raises(InputError, match="HPatches folder not found"):
        list_sequences(tmp_path / "nowhere")
    (tmp_path / "v_talent").mkdir()
    with pytest.raises(InputError, match="no i_"):
        list_sequences(tmp_path)


def test_keypoints_from_a_smaller_grid_return_to_native_pixels():
    # a 3D point seen with K on the native 200 x 100 image and with the resized camera's K on the 100 x 50 grid:
    # carrying its grid pixel back must give its native pixel, whatever pixel convention Camera follows
    K = np.array([[150.0, 0, 99.5], [0, 150, 49.5], [0, 0, 1]])
    points = np.array([[0.3, -0.2, 2.0], [-0.5, 0.1, 3.0]])
    grid = (Camera(K, (100, 200)).resized((50, 100)).K @ points.T).T
    native = (K @ points.T).T
    features = {"keypoints": (grid[:, :2] / grid[:, 2:]).astype(np.float32),
                "image_size": np.array([100, 50]), "native_size": np.array([200, 100])}
    np.testing.assert_allclose(native_keypoints(features), native[:, :2] / native[:, 2:], atol=1e-4)
    same = {**features, "image_size": features["native_size"]}
    np.testing.assert_array_equal(native_keypoints(same), features["keypoints"])


@POSELIB
def test_opencv_and_poselib_agree_on_the_synthetic_sequences(hpatches, tmp_path):
    opencv = _evaluate(tmp_path, hpatches)
    poselib = _evaluate(tmp_path, hpatches, estimator="poselib")
    assert poselib["mma"] == opencv["mma"]  # the same matches
    errors = [[row["corner_error_px"] for s in result["per_sequence"] for row in s["pairs"]]
              for result in (opencv, poselib)]
    np.testing.assert_allclose(errors[0], errors[1], atol=1.5)
    assert abs(opencv["auc@5"] - poselib["auc@5"]) < 5
