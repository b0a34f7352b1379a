import numpy as np
import pytest

from labelgen.errors import ConfigError, InputError
from labelgen.eval.export_features import export_features
from labelgen.eval.extractors import (
    GessExtractor,
    OpenCVExtractor,
    PrecomputedFeatures,
    build_extractor,
)
from labelgen.eval.features import FeatureSource
from labelgen.eval.homography import HomographyProtocol
from labelgen.eval.images import ImageItem
from labelgen.testing.eval_scenes import texture


def _items(hpatches, names=("v_bird/1", "v_bird/2")):
    return [ImageItem(name, hpatches / f"{name}.ppm", f"{name}.ppm") for name in names]


def test_opencv_features_have_the_common_layout(hpatches):
    for kind, dtype, width in (("sift", np.float32, 128), ("orb", np.uint8, 32)):
        extractor = OpenCVExtractor(kind, max_keypoints=100, long_side=None)
        (_, features), = extractor.extract(_items(hpatches)[:1])
        n = len(features["keypoints"])
        assert 50 <= n <= 100 and features["descriptors"].shape == (n, width)
        assert features["descriptors"].dtype == dtype and features["keypoints"].dtype == np.float32
        assert np.all(np.diff(features["scores"]) <= 0)
        np.testing.assert_array_equal(features["image_size"], [240, 180])
        np.testing.assert_array_equal(features["native_size"], [240, 180])


def test_opencv_extractor_on_a_blank_image_gives_no_keypoints():
    orb = OpenCVExtractor("orb", max_keypoints=10, long_side=None)
    features = orb.detect(np.zeros((64, 64, 3), np.uint8))
    assert features["keypoints"].shape == (0, 2) and features["descriptors"].shape == (0, 32)


def test_unreadable_image_comes_back_as_its_error(tmp_path):
    item = ImageItem("x", tmp_path / "missing.ppm", "missing.ppm")
    (_, error), = OpenCVExtractor("sift", max_keypoints=10, long_side=None).extract([item])
    assert isinstance(error, InputError) and error.kind == "missing_image"


def test_build_extractor_rejects_bad_specs(tmp_path):
    with pytest.raises(ConfigError, match="unknown extractor 'surf'"):
        build_extractor("surf", max_keypoints=10, long_side=None)
    with pytest.raises(InputError, match="checkpoint not found"):
        build_extractor(str(tmp_path / "nope.pt"), max_keypoints=10, long_side=None, device_name="cpu")
    with pytest.raises(InputError, match="features file not found"):
        build_extractor(f"features:{tmp_path / 'nope.h5'}", max_keypoints=10, long_side=None)
    (tmp_path / "junk.h5").write_bytes(b"junk")
    with pytest.raises(InputError, match="cannot open features file"):
        build_extractor(f"features:{tmp_path / 'junk.h5'}", max_keypoints=10, long_side=None)


def test_gess_checkpoint_runs_batched_and_matches_its_exported_features(tiny_checkpoint, small_hpatches,
                                                                         tmp_path):
    hpatches = small_hpatches
    gess = build_extractor(str(tiny_checkpoint), max_keypoints=64, long_side=None, nms=2, device_name="cpu",
                           batch_size=3)
    assert isinstance(gess, GessExtractor) and gess.fingerprint()["extractor"] == "gess"
    protocol = HomographyProtocol(hpatches, progress=False)
    pairs = protocol.load_pairs()
    items = [item for pair in pairs for item in pair.items]
    direct = protocol.evaluate(pairs, FeatureSource(gess, items, tmp_path / "cache", progress=False))
    assert set(direct) == {"mma", "auc@1", "auc@3", "auc@5", "sequences", "i", "v", "per_sequence"}
    assert direct["sequences"] == 2 and all(0 <= value <= 100 for value in direct["mma"].values())

    export_features(tiny_checkpoint, hpatches, tmp_path / "f.h5", top_k=64, nms=2, batch_size=5,
                    progress=False)
    stored = PrecomputedFeatures(tmp_path / "f.h5")
    features = stored.load(items[0])
    assert features["descriptors"].shape[1] == 16 and features["native_size"].tolist() == [128, 96]
    from_file = protocol.evaluate(pairs, FeatureSource(stored, items, tmp_path / "unused", progress=False))
    assert from_file["mma"] == direct["mma"] and from_file["auc@3"] == direct["auc@3"]
    assert not (tmp_path / "unused").exists()  # precomputed features are not cached


def test_precomputed_features_lookup_and_binary_descriptors(tmp_path):
    import cv2
    import h5py

    cv2.imwrite(str(tmp_path / "a.png"), texture((40, 60), 0))
    with h5py.File(tmp_path / "orb.h5", "w") as h5:
        h5["scene/a/keypoints"] = np.array([[1.0, 2.0], [3.0, 4.0]], np.float32)
        h5["scene/a/descriptors"] = np.zeros((2, 32), np.uint8)
        h5["broken/keypoints"] = np.zeros((3, 2), np.float32)
        h5["broken/descriptors"] = np.zeros((2, 8), np.float32)
    stored = PrecomputedFeatures(tmp_path / "orb.h5")
    features = stored.load(ImageItem("scene/a", tmp_path / "a.png", "images/a.png"))  # found by key
    assert features["descriptors"].dtype == np.uint8 and features["scores"].tolist() == [1.0, 1.0]
    np.testing.assert_array_equal(features["image_size"], [60, 40])  # no image_size stored: native
    with pytest.raises(InputError, match="no features for"):
        stored.load(ImageItem("other", tmp_path / "a.png", "other.png"))
    with pytest.raises(InputError, match="to pair with the keypoints"):
        stored.load(ImageItem("broken", tmp_path / "a.png", "broken"))
