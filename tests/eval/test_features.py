import hashlib
import shutil

import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.eval.extractors import OpenCVExtractor
from labelgen.eval.features import FeatureCache, FeatureSource, cache_folder
from labelgen.eval.images import ImageItem


class CountingSift(OpenCVExtractor):
    def __init__(self):
        super().__init__("sift", max_keypoints=200, long_side=None)
        self.described = []

    def detect(self, rgb):
        self.described.append(rgb.shape)
        return super().detect(rgb)


def _items(hpatches, sequence="v_bird"):
    return [ImageItem(f"{sequence}/{k}", hpatches / sequence / f"{k}.ppm", f"{sequence}/{k}.ppm")
            for k in range(1, 4)]


def _entry(cache_base, path):
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return next(cache_base.glob("sift-*")) / digest[:2] / f"{digest}.npz"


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

    _entry(tmp_path, items[2].path).unlink()  # as if the first run had stopped before image 3
    _entry(tmp_path, items[1].path).write_bytes(b"damaged")
    third = CountingSift()
    resumed = FeatureSource(third, items, tmp_path, progress=False)
    assert len(third.described) == 1 and resumed.extracted == 1
    np.testing.assert_array_equal(resumed.get(items[1])["keypoints"], reference["keypoints"])  # re-described
    assert len(third.described) == 2
    assert not list(tmp_path.rglob("*.tmp"))


def test_the_same_names_under_another_root_are_described_again(hpatches, tmp_path):
    """The cache is keyed by content: scene B with scene A's image names must not get A's features."""
    root_a, root_b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(hpatches / "v_bird", root_a / "s")
    shutil.copytree(hpatches / "v_yard", root_b / "s")
    cache = tmp_path / "cache"
    first = FeatureSource(CountingSift(), _items(root_a, "s"), cache, progress=False)
    second = FeatureSource(CountingSift(), _items(root_b, "s"), cache, progress=False)
    assert first.extracted == second.extracted == 3
    item_a, item_b = _items(root_a, "s")[0], _items(root_b, "s")[0]
    assert not np.array_equal(first.get(item_a)["keypoints"], second.get(item_b)["keypoints"])

    (root_b / "s" / "1.ppm").write_bytes((root_a / "s" / "1.ppm").read_bytes())  # changed in place
    third = FeatureSource(CountingSift(), _items(root_b, "s"), cache, progress=False)
    assert third.extracted == 0  # its new content is scene A's image, already described
    np.testing.assert_array_equal(third.get(item_b)["keypoints"], first.get(item_a)["keypoints"])


def test_names_that_sanitise_alike_do_not_share_an_entry(hpatches, tmp_path):
    root = tmp_path / "r"
    root.mkdir()
    shutil.copy(hpatches / "v_bird" / "1.ppm", root / "a b.ppm")
    shutil.copy(hpatches / "v_yard" / "1.ppm", root / "a_b.ppm")
    items = [ImageItem(name, root / f"{name}.ppm", f"{name}.ppm") for name in ("a b", "a_b")]
    source = FeatureSource(CountingSift(), items, tmp_path / "cache", progress=False)
    assert source.extracted == 2
    assert not np.array_equal(source.get(items[0])["keypoints"], source.get(items[1])["keypoints"])


def test_a_cache_entry_outside_the_feature_layout_is_described_again(hpatches, tmp_path, capsys):
    items = _items(hpatches)[:1]
    reference = FeatureSource(CountingSift(), items, tmp_path, progress=False).get(items[0])
    entry = _entry(tmp_path, items[0].path)
    cache = FeatureCache(entry.parent.parent, CountingSift().fingerprint())
    cache.save(entry.stem, {"keypoints": np.zeros(3, np.float32), "scores": np.zeros(3, np.float32),
                            "descriptors": np.zeros((3, 128), np.float32), "image_size": [240, 180],
                            "native_size": [240, 180]})
    again = CountingSift()
    features = FeatureSource(again, items, tmp_path, progress=False).get(items[0])
    assert len(again.described) == 1 and "keypoints must be (N, 2)" in capsys.readouterr().err
    np.testing.assert_array_equal(features["keypoints"], reference["keypoints"])


def test_a_missing_image_is_the_extractors_failure(tmp_path):
    item = ImageItem("gone", tmp_path / "gone.ppm", "gone.ppm")
    source = FeatureSource(CountingSift(), [item], tmp_path / "cache", progress=False)
    with pytest.raises(InputError) as caught:
        source.get(item)
    assert caught.value.kind == "missing_image" and caught.value.path.endswith("gone.ppm")


def test_a_wrong_root_names_a_few_skipped_images_and_counts_the_rest(tmp_path, capsys):
    """A wrong --root over MegaDepth-1500 printed one "skipped image" line per image (about 1500)."""
    items = [ImageItem(f"gone{k}", tmp_path / f"gone{k}.ppm", f"gone{k}.ppm") for k in range(10)]
    source = FeatureSource(CountingSift(), items, tmp_path / "cache", progress=False)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 4 and all("skipped image" in line for line in lines[:3])
    assert lines[3].endswith("7 more image(s) skipped; each pair's failure is in results.json")
    assert {key: error.kind for key, error in source.failures.items()} == {f"gone{k}": "missing_image"
                                                                          for k in range(10)}


def test_a_different_setting_gets_its_own_cache_folder(tmp_path):
    a = cache_folder(tmp_path, "sift", {"max_keypoints": 10})
    assert a == cache_folder(tmp_path, "sift", {"max_keypoints": 10})
    assert a != cache_folder(tmp_path, "sift", {"max_keypoints": 20})
    assert cache_folder(tmp_path, "runs/x/last.pt", {}).name.startswith("last.pt-")


def test_cache_entries_are_named_by_digest_only(tmp_path):
    cache = FeatureCache(tmp_path / "c", {"x": 1})
    digest = "ab" + "0" * 62
    assert cache.path(digest) == tmp_path / "c" / "ab" / f"{digest}.npz"
    with pytest.raises(ValueError, match="not a SHA-256"):
        cache.path("../../etc/passwd")
    assert (tmp_path / "c" / "fingerprint.json").is_file()


def test_an_entry_copied_over_another_images_is_described_again(hpatches, tmp_path, capsys):
    """`cp A.npz B.npz` in the cache gave image B image A's features, counted as cached."""
    items = _items(hpatches)
    first = FeatureSource(CountingSift(), items, tmp_path, progress=False)
    reference = first.get(items[1])
    entry = _entry(tmp_path, items[1].path)
    shutil.copy(_entry(tmp_path, items[0].path), entry)
    again = CountingSift()
    source = FeatureSource(again, items, tmp_path, progress=False)
    features = source.get(items[1])
    np.testing.assert_array_equal(features["keypoints"], reference["keypoints"])
    assert len(again.described) == 1 and source.damaged == 1
    assert f"ignoring damaged cache file {entry} (written for another image or extractor)" in capsys.readouterr().err


def test_an_entry_of_another_extractor_setting_is_not_read(hpatches, tmp_path, capsys):
    """An entry moved into the folder of other settings is refused by the key it holds, not by where it lies."""
    items = _items(hpatches)[:1]
    FeatureSource(CountingSift(), items, tmp_path, progress=False)
    entry = _entry(tmp_path, items[0].path)
    other = OpenCVExtractor("sift", max_keypoints=50, long_side=None)
    target = cache_folder(tmp_path, other.name, other.fingerprint()) / entry.parent.name / entry.name
    target.parent.mkdir(parents=True)
    shutil.copy(entry, target)
    features = FeatureSource(other, items, tmp_path, progress=False).get(items[0])
    assert len(features["keypoints"]) <= 50 and "written for another image or extractor" in capsys.readouterr().err


def _mutations(data: bytes, rng: np.random.Generator, count: int):
    """`count` damaged copies of `data`: flipped bytes, cuts, insertions, zeroed or random runs, anywhere."""
    for k in range(count):
        damaged = bytearray(data)
        at = int(rng.integers(len(data)))
        run = int(rng.integers(1, 64))
        kind = k % 5
        if kind == 0:
            for where in rng.integers(len(data), size=int(rng.integers(1, 9))):
                damaged[where] ^= int(rng.integers(1, 256))
        elif kind == 1:
            del damaged[at:]
        elif kind == 2:
            damaged[at:at] = rng.bytes(run)
        elif kind == 3:
            damaged[at:at + run] = bytes(len(damaged[at:at + run]))
        else:
            damaged[at:at + run] = rng.bytes(len(damaged[at:at + run]))
        yield bytes(damaged)


def test_a_damaged_entry_whatever_the_damage_is_counted_and_never_read_as_features(tmp_path, capsys):
    """35k mutations of eval-cache entries escaped as tracebacks (NotImplementedError, RuntimeError,
    tokenize.TokenError, ...). A small entry, so most mutations hit its zip and npy headers: each gives the
    entry's own features (the damage hit nothing they depend on) or is counted and named as damaged; none
    raises and none gives other features."""
    cache = FeatureCache(tmp_path, {"extractor": "test"})
    digest = "ab" * 32
    rng = np.random.default_rng(5)
    reference = {"keypoints": 9 * rng.random((3, 2), dtype=np.float32), "scores": rng.random(3, dtype=np.float32),
                 "descriptors": rng.random((3, 4), dtype=np.float32), "image_size": np.array([9, 9]),
                 "native_size": np.array([9, 9])}
    cache.save(digest, reference)
    entry = cache.path(digest)
    pristine = entry.read_bytes()
    for mutated in _mutations(pristine, np.random.default_rng(0), 600):
        entry.write_bytes(mutated)
        features = cache.load(digest, "image")
        if features is None:
            assert cache.damaged[-1] == entry
        else:
            for name, value in reference.items():
                np.testing.assert_array_equal(features[name], value)
    assert len(cache.damaged) > 500
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == len(cache.damaged)
    assert all(line.startswith(f"labelgen eval: ignoring damaged cache file {entry} (") for line in lines)
