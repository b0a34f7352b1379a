"""hloc's features.h5 / matches.h5: written and read in hloc's pixel convention, proved against pycolmap's."""
import json

import cv2
import h5py
import numpy as np
import pytest

from labelgen.cli import main
from labelgen.errors import InputError
from labelgen.eval.export_features import export_features
from labelgen.eval.extractors import OpenCVExtractor, PrecomputedFeatures, build_extractor
from labelgen.eval.feature_layout import checked_features
from labelgen.eval.feature_writer import feature_file
from labelgen.eval.hloc_layout import names_to_pair, pairs_of, to_colmap
from labelgen.eval.images import ImageItem
from labelgen.eval.matching import Matcher
from labelgen.ops.camera import Camera
from labelgen.testing.eval_scenes import texture

pycolmap = pytest.importorskip("pycolmap")

NATIVE_HW, DETECTED_HW = (120, 160), (75, 100)  # detection on a 1.6x smaller grid, as --resize 100 gives


def _posed_model():
    """A pycolmap model of one PINHOLE image and 3D points in its view; -> (model, points (N, 3))."""
    model = pycolmap.Reconstruction()
    model.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=NATIVE_HW[1], height=NATIVE_HW[0],
                                                      params=[151.0, 143.0, 81.3, 58.7], camera_id=1))
    image = pycolmap.Image(name="a.png", points2D=pycolmap.Point2DList(), camera_id=1, image_id=1)
    rotation = pycolmap.Rotation3d(np.array([0.02, -0.05, 0.01, 1.0]) / np.linalg.norm([0.02, -0.05, 0.01, 1.0]))
    model.add_image_with_trivial_frame(image, pycolmap.Rigid3d(rotation, np.array([0.1, -0.2, 0.5])))
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(-0.8, 0.8, 40), rng.uniform(-0.6, 0.6, 40), rng.uniform(2.5, 4.0, 40)])
    return model, points


def _project(K: np.ndarray, cam_from_world: np.ndarray, points: np.ndarray) -> np.ndarray:
    """labelgen's pinhole projection (N, 2) of world points through K (3, 3) and [R | t] (3, 4)."""
    uvw = (K @ (cam_from_world[:, :3] @ points.T + cam_from_world[:, 3:])).T
    return uvw[:, :2] / uvw[:, 2:]


def _colmap_and_labelgen(model, points):
    """pycolmap's projections (N, 2) (its pixel convention) and the image's K in labelgen's (centres at
    integers: COLMAP's principal point less 0.5) with its [R | t]."""
    image = model.images[1]
    colmap_uv = np.array([image.project_point(point) for point in points])
    K = model.cameras[1].calibration_matrix().copy()
    K[:2, 2] -= 0.5
    return colmap_uv, K, image.cam_from_world().matrix()


def test_hloc_keypoints_plus_half_are_pycolmaps_pixels(tmp_path):
    """A perfect detector on a smaller grid, in labelgen's convention, written in hloc's layout: adding 0.5 (as
    hloc's triangulation does when it imports keypoints) gives the pixel pycolmap projects the point to."""
    model, points = _posed_model()
    colmap_uv, K, cam_from_world = _colmap_and_labelgen(model, points)
    detected = _project(Camera(K, NATIVE_HW).resized(DETECTED_HW).K, cam_from_world, points)
    n = len(points)
    features = checked_features({"keypoints": detected, "scores": np.linspace(1, 0, n),
                                 "descriptors": np.eye(n, 8, dtype=np.float32), "image_size": [100, 75],
                                 "native_size": [160, 120]}, path=tmp_path, what="a.png")
    with feature_file(tmp_path / "f.h5", "hloc", {}) as writer:
        writer.add("a.png", features, None)
    with h5py.File(tmp_path / "f.h5") as h5:
        group = h5["a.png"]
        assert group["keypoints"].dtype == np.float32 and group["descriptors"].shape == (8, n)
        assert group["image_size"][()].tolist() == [160, 120]
        assert group["keypoints"].attrs["uncertainty"] == pytest.approx(1.6)
        assert np.abs(to_colmap(group["keypoints"][()]) - colmap_uv).max() < 0.01


def test_an_hloc_file_is_read_on_the_stored_grid_labelgen_projects_onto(tmp_path):
    """What hloc writes for those points (pycolmap's pixels less 0.5, descriptors D x N, no format attribute)
    is read as keypoints that labelgen's own K projects the points onto, within 0.01 px."""
    model, points = _posed_model()
    colmap_uv, K, cam_from_world = _colmap_and_labelgen(model, points)
    cv2.imwrite(str(tmp_path / "a.png"), texture(NATIVE_HW, 0))
    with h5py.File(tmp_path / "hloc.h5", "w") as h5:
        h5["a.png/keypoints"] = (colmap_uv - 0.5).astype(np.float32)
        h5["a.png/descriptors"] = np.random.default_rng(0).normal(size=(8, len(points))).astype(np.float32)
        h5["a.png/scores"] = np.ones(len(points), np.float32)
        h5["a.png/image_size"] = np.array([160, 120])
        for key in ("keypoints", "descriptors", "scores"):  # hloc's default as_half stores float16
            h5[f"half.png/{key}"] = h5[f"a.png/{key}"][()].astype(np.float16)
    reader = PrecomputedFeatures(tmp_path / "hloc.h5")
    features = reader.load(ImageItem("a", tmp_path / "a.png", "a.png"))
    assert features["descriptors"].shape == (len(points), 8)
    assert np.abs(features["keypoints"] - _project(K, cam_from_world, points)).max() < 0.01
    half = reader.load(ImageItem("half", tmp_path / "a.png", "half.png"))
    assert half["keypoints"].dtype == half["descriptors"].dtype == np.float32
    assert np.abs(half["keypoints"] - features["keypoints"]).max() <= 0.0625  # half float16's step in [128, 256)


def test_a_features_file_labelgen_writes_in_hlocs_layout_reads_back_unchanged(hpatches, tmp_path):
    items = [ImageItem(f"v_bird/{k}", hpatches / "v_bird" / f"{k}.ppm", f"v_bird/{k}.ppm") for k in (1, 2)]
    export_features("sift", hpatches / "v_bird", tmp_path / "f.h5", top_k=300, layout="hloc", progress=False)
    with h5py.File(tmp_path / "f.h5") as h5:
        assert h5.attrs["format"] == "hloc" and h5["1.ppm/descriptors"].shape[0] == 128
    reader = PrecomputedFeatures(tmp_path / "f.h5")
    direct = dict(OpenCVExtractor("sift", max_keypoints=300, long_side=None).extract(items))
    for item in items:
        stored = reader.load(ImageItem(item.key, item.path, item.path.name))
        for key in ("keypoints", "scores", "descriptors", "image_size", "native_size"):
            np.testing.assert_array_equal(stored[key], direct[item][key])


def test_the_layout_is_told_by_shapes_or_named(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), texture((40, 60), 0))
    item = ImageItem("a", tmp_path / "a.png", "a.png")
    with h5py.File(tmp_path / "square.h5", "w") as h5:  # 8 keypoints, 8-wide descriptors: either layout
        h5["a.png/keypoints"] = np.random.default_rng(0).uniform(0, 30, (8, 2)).astype(np.float32)
        h5["a.png/descriptors"] = np.arange(64, dtype=np.float32).reshape(8, 8)
    with pytest.raises(InputError, match="do not tell labelgen's layout from hloc's.*hloc:FILE.h5"):
        PrecomputedFeatures(tmp_path / "square.h5").load(item)
    as_hloc = PrecomputedFeatures(tmp_path / "square.h5", layout="hloc").load(item)
    as_labelgen = PrecomputedFeatures(tmp_path / "square.h5", layout="labelgen").load(item)
    np.testing.assert_array_equal(as_hloc["descriptors"], as_labelgen["descriptors"].T)
    named = build_extractor(f"hloc:{tmp_path / 'square.h5'}")
    assert named.layout == "hloc" and named.name.startswith("hloc:")
    np.testing.assert_array_equal(named.load(item)["descriptors"], as_hloc["descriptors"])


def test_matches_h5_has_hlocs_pair_keys_and_int16_matches(hpatches, tmp_path):
    folder = hpatches / "v_bird"
    export_features("sift", folder, tmp_path / "f.h5", top_k=200, layout="hloc", progress=False)
    (tmp_path / "pairs.txt").write_text("# pairs\n1.ppm 2.ppm\n2.ppm 1.ppm\n\n1.ppm 3.ppm\n1.ppm gone.ppm\n")
    out = tmp_path / "m.h5"
    assert main(["export-features", "--extractor", "sift", "--images", str(folder), "--top-k", "200",
                 "--layout", "hloc", "--out", str(tmp_path / "f.h5"), "--pairs", str(tmp_path / "pairs.txt"),
                 "--matches", str(out), "--no-progress"]) == 0
    reader = PrecomputedFeatures(tmp_path / "f.h5")
    features = {k: reader.load(ImageItem(k, folder / k, k)) for k in ("1.ppm", "2.ppm", "3.ppm")}
    with h5py.File(out) as h5:
        assert sorted(h5) == ["1.ppm"] and sorted(h5["1.ppm"]) == ["2.ppm", "3.ppm"]  # 2-1 is 1-2: once
        for other in ("2.ppm", "3.ppm"):
            group = h5[names_to_pair("1.ppm", other)]
            assert group["matches0"].dtype == np.int16 and group["matching_scores0"].dtype == np.float16
            assert len(group["matches0"]) == len(features["1.ppm"]["keypoints"])
            expected = Matcher("mnn")(features["1.ppm"]["descriptors"], features[other]["descriptors"])
            np.testing.assert_array_equal(pairs_of(group["matches0"][()]), expected)
    assert names_to_pair("s/a.jpg", "s/b.jpg") == "s-a.jpg/s-b.jpg"
    assert names_to_pair("s/a.jpg", "s/b.jpg", "_") == "s-a.jpg_s-b.jpg"  # hloc's older files


def test_a_pair_list_line_that_is_not_two_names_is_one_line(hpatches, tmp_path, capsys):
    (tmp_path / "pairs.txt").write_text("1.ppm 2.ppm 0.5\n")
    assert main(["export-features", "--extractor", "orb", "--images", str(hpatches / "v_bird"), "--out",
                 str(tmp_path / "f.h5"), "--pairs", str(tmp_path / "pairs.txt"), "--matches",
                 str(tmp_path / "m.h5"), "--no-progress"]) == 2
    assert "line 1: expected two image names, got 3" in capsys.readouterr().err
    assert not (tmp_path / "m.h5").exists()


def test_an_eval_exports_its_cache_in_hlocs_layout_and_evaluating_that_file_gives_the_same_table(hpatches,
                                                                                                tmp_path):
    def results(extractor, out, *extra):
        assert main(["eval", "homography", "--root", str(hpatches), "--extractor", extractor, "--max-keypoints",
                     "500", "--out", str(out), "--no-progress", *extra]) == 0
        return json.loads((out / "results.json").read_text())

    direct = results("sift", tmp_path / "a", "--export-features", "hloc")
    matches, = (tmp_path / "a" / "features").glob("sift-*-matches.h5")
    features = matches.with_name(matches.name.replace("-matches", ""))
    with h5py.File(features) as h5, h5py.File(matches) as m:
        assert h5.attrs["format"] == "hloc" and "v_bird/1.ppm" in h5 and h5["v_bird/1.ppm/descriptors"].shape[0] == 128
        assert names_to_pair("v_bird/1.ppm", "v_bird/2.ppm") in m
    again = results(f"features:{features}", tmp_path / "b")
    assert again["mma"] == direct["mma"] and again["auc@3"] == direct["auc@3"]
