"""features:FILE.h5 tied to its images by sha256, and capped by the extractor spec like every extractor."""
import argparse
import json
import shutil

import h5py
import numpy as np
import pytest

from labelgen.cli import main
from labelgen.errors import ConfigError
from labelgen.eval.cli import max_keypoints_of
from labelgen.eval.export_features import export_features
from labelgen.eval.extractor_specs import ExtractorSpec
from labelgen.eval.extractors import build_extractor
from labelgen.eval.hloc_layout import DIGEST_ATTR
from labelgen.eval.homography import HomographyProtocol
from labelgen.eval.images import ImageItem


def _root(hpatches, tmp_path, name, pixels_of):
    """An HPatches root whose v_bird holds `pixels_of`'s images (same names and sizes)."""
    root = tmp_path / name
    shutil.copytree(hpatches / pixels_of, root / "v_bird")
    return root


def _eval(root, features, out, *extra):
    return main(["eval", "homography", "--root", str(root), "--extractor", f"features:{features}", "--out",
                 str(out), "--no-progress", *extra])


def test_features_of_another_image_set_are_refused_naming_the_first_image(hpatches, tmp_path, capsys):
    exported = _root(hpatches, tmp_path, "a", "v_bird")
    features = tmp_path / "f.h5"
    export_features("sift", exported, features, top_k=200, progress=False)
    with h5py.File(features) as h5:
        assert len(h5["v_bird/1.ppm"].attrs[DIGEST_ATTR]) == 64
    assert _eval(exported, features, tmp_path / "ok") == 0
    other = _root(hpatches, tmp_path, "b", "v_yard")  # same names and sizes, other pixels
    capsys.readouterr()
    assert _eval(other, features, tmp_path / "o") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "6 of 6 image(s) are not the ones these features were exported from" in err[0]
    assert f"the first: {other / 'v_bird' / '1.ppm'} (group 'v_bird/1.ppm')" in err[0]
    assert "export the features of these images again" in err[0]
    assert not (tmp_path / "o" / "results.json").exists()


def test_a_file_without_digests_is_read_with_one_note(hpatches, tmp_path, capsys):
    root = _root(hpatches, tmp_path, "a", "v_bird")
    features = tmp_path / "f.h5"
    export_features("sift", root, features, top_k=200, progress=False)
    with h5py.File(features, "a") as h5:  # as hloc's own files are
        for name in list(h5["v_bird"]):
            del h5["v_bird"][name].attrs[DIGEST_ATTR]
    assert _eval(root, features, tmp_path / "o") == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if "no sha256" in line]
    assert len(notes) == 1 and "6 image(s) have no sha256" in notes[0] and "hloc's own files" in notes[0]


def test_precomputed_features_are_capped_to_the_best_by_score(hpatches, tmp_path):
    root = _root(hpatches, tmp_path, "a", "v_bird")
    features = tmp_path / "f.h5"
    export_features("sift", root, features, top_k=300, progress=False)
    item = ImageItem("v_bird/1", root / "v_bird" / "1.ppm", "v_bird/1.ppm")
    full = build_extractor(ExtractorSpec(f"features:{features}", max_keypoints=5000)).load(item)
    with h5py.File(features, "a") as h5:  # the file's order is not by score: the cap must sort
        group = h5["v_bird/1.ppm"]
        order = np.random.default_rng(0).permutation(len(full["keypoints"]))
        for key in ("keypoints", "scores", "descriptors"):
            data = group[key][()][order]
            del group[key]
            group[key] = data
    capped = build_extractor(ExtractorSpec(f"features:{features}", max_keypoints=50)).load(item)
    best = np.argsort(-full["scores"], kind="stable")[:50]
    assert len(full["keypoints"]) > 50 and len(capped["keypoints"]) == 50
    np.testing.assert_array_equal(np.sort(capped["scores"]), np.sort(full["scores"][best]))
    assert capped["descriptors"].shape == (50, 128)

    assert _eval(root, features, tmp_path / "o", "--max-keypoints", "50") == 0
    config = json.loads((tmp_path / "o" / "results.json").read_text())["config"]
    assert config["max_keypoints"] == 50 and config["features"]["max_keypoints"] == 50


def test_the_keypoint_cap_is_the_specs_and_defaults_to_the_protocols():
    class Aachen(HomographyProtocol):
        default_max_keypoints = 10000

    assert max_keypoints_of(argparse.Namespace(max_keypoints=None), Aachen) == 10000
    assert max_keypoints_of(argparse.Namespace(max_keypoints=64), Aachen) == 64
    assert build_extractor(ExtractorSpec("sift", max_keypoints=10000)).max_keypoints == 10000
    with pytest.raises(ConfigError, match="--max-keypoints and --batch-size must be >= 1"):
        ExtractorSpec("orb", max_keypoints=0)
    with pytest.raises(ConfigError, match="unknown extractor 'surf'"):
        ExtractorSpec("surf")
