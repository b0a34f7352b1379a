import numpy as np

from labelgen.eval.extractors import ImageItem, OpenCVExtractor
from labelgen.eval.features import FeatureCache, FeatureSource, cache_folder


class CountingSift(OpenCVExtractor):
    def __init__(self):
        super().__init__("sift", max_keypoints=200, long_side=None)
        self.described = []

    def detect(self, rgb):
        self.described.append(rgb.shape)
        return super().detect(rgb)


def _items(hpatches):
    return [ImageItem(f"v_bird/{k}", hpatches / "v_bird" / f"{k}.ppm", f"v_bird/{k}.ppm")
            for k in range(1, 4)]


def test_a_second_run_reuses_the_cache_and_an_interrupted_one_resumes(hpatches, tmp_path):
    items = _items(hpatches)
    first = CountingSift()
    source = FeatureSource(first, items + items[:1], tmp_path, progress=False)
    assert len(first.described) == 3 and source.extracted == 3
    reference = source.get(items[1])

    second = CountingSift()
    again = FeatureSource(second, items, tmp_path, progress=False)
    assert second.described == [] and again.extracted == 0
    np.testing.assert_array_equal(again.get(items[1])["descriptors"], reference["descriptors"])

    cache = next(tmp_path.glob("sift-*"))
    (cache / "v_bird" / "3.npz").unlink()  # as if the first run had stopped before image 3
    (cache / "v_bird" / "2.npz").write_bytes(b"damaged")
    third = CountingSift()
    resumed = FeatureSource(third, items, tmp_path, progress=False)
    assert len(third.described) == 1 and resumed.extracted == 1
    np.testing.assert_array_equal(resumed.get(items[1])["keypoints"], reference["keypoints"])  # re-described
    assert len(third.described) == 2


def test_a_different_setting_gets_its_own_cache_folder(tmp_path):
    a = cache_folder(tmp_path, "sift", {"max_keypoints": 10})
    assert a == cache_folder(tmp_path, "sift", {"max_keypoints": 10})
    assert a != cache_folder(tmp_path, "sift", {"max_keypoints": 20})
    assert cache_folder(tmp_path, "runs/x/last.pt", {}).name.startswith("last.pt-")


def test_cache_paths_stay_inside_the_folder(tmp_path):
    cache = FeatureCache(tmp_path / "c", {"x": 1})
    assert cache.path("../../etc/passwd").is_relative_to(tmp_path / "c")
    assert cache.path("0015/a b").name == "a_b.npz"
    assert (tmp_path / "c" / "fingerprint.json").is_file()
