"""What tying features:FILE.h5 to its images costs: the sha256 of every evaluated image checked against the one
export-features recorded (PrecomputedFeatures.check_images), next to the HPatches evaluation it guards, in the
same run. Synthetic HPatches-layout sequences (labelgen.testing.eval_scenes) at HxW, SIFT features.

  python benchmarks/features_digest.py [--sequences 4] [--hw 480 640] [--repeats 2]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from labelgen.eval.export_features import export_features
from labelgen.eval.extractors import build_extractor
from labelgen.eval.features import FeatureSource
from labelgen.eval.homography import HomographyProtocol
from labelgen.testing.eval_scenes import make_hpatches

NAMES = ("i_lamp", "i_wall", "v_bird", "v_yard", "i_dome", "v_tower")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=4)
    parser.add_argument("--hw", type=int, nargs=2, default=(480, 640))
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root, features = Path(tmp) / "hp", Path(tmp) / "f.h5"
        make_hpatches(root, NAMES[: args.sequences], hw=tuple(args.hw))
        export_features("sift", root, features, top_k=2048, progress=False)
        protocol = HomographyProtocol(root, progress=False)
        pairs = protocol.load_pairs()
        items = [item for pair in pairs for item in pair.items]
        extractor = build_extractor(f"features:{features}")
        for _ in range(args.repeats):
            start = time.perf_counter()
            extractor.check_images(items)
            checked = time.perf_counter()
            protocol.evaluate(pairs, FeatureSource(extractor, items, Path(tmp) / "unused", progress=False))
            done = time.perf_counter()
            print(f"{len({item.key for item in items})} images: check {checked - start:.3f} s, evaluation (with its own check) "
                  f"{done - checked:.3f} s, ratio {(checked - start) / (done - checked):.3f}")


if __name__ == "__main__":
    main()
