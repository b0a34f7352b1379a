"""What the colmap input kind's model work costs, apart from the per-image header checks every kind does:
reading a binary model (load_model: the walk of its files and the check of their references, then pycolmap's
read; each timed apart too), collecting each image's points and
normalised depths (Covisibility.of) and the covisibility pairs (covisible_pairs), with and without D2-Net's
scale ratio, and the points a run hands its shards to check MoGe-2's depth against (io.sfm_scale.model_points,
which reads the model again). The model is synthetic: IMAGES cameras along a path, POINTS 3D points, each seen by TRACK images
close to one another on the path (as in a MegaDepth scene: 1-2k images, ~10^5 points, tracks of ~10-20).

  python benchmarks/colmap_index.py [--images 300] [--points 30000] [--track 10]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pycolmap

from labelgen.io.colmap import Covisibility, covisible_pairs, load_model
from labelgen.io.colmap_files import check_references, read_binary_tables
from labelgen.io.sfm_scale import model_points


def synthetic_model(n_images: int, n_points: int, track: int, seed: int = 0) -> pycolmap.Reconstruction:
    rng = np.random.default_rng(seed)
    first = rng.integers(0, n_images - 2 * track, n_points)
    seen_by = [np.sort(start + rng.choice(2 * track, track, replace=False)) for start in first]
    observations: list[list[int]] = [[] for _ in range(n_images)]
    for point, images in enumerate(seen_by):
        for image in images:
            observations[image].append(point)
    model = pycolmap.Reconstruction()
    model.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=1600, height=1200,
                                                      params=[1200.0, 1200.0, 800.0, 600.0], camera_id=1))
    index_in_image = {}
    for image_id in range(n_images):
        keypoints = rng.uniform(0, 1200, (len(observations[image_id]), 2))
        image = pycolmap.Image(name=f"{image_id:05d}.jpg", keypoints=keypoints, camera_id=1, image_id=image_id + 1)
        model.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(),
                                                                   np.array([0.0, 0.0, -0.01 * image_id])))
        for k, point in enumerate(observations[image_id]):
            index_in_image[point, image_id] = k
    for point, images in enumerate(seen_by):
        elements = pycolmap.Track()
        for image in images.tolist():
            elements.add_element(image + 1, index_in_image[point, image])
        model.add_point3D_with_id(point + 1, pycolmap.Point3D(xyz=rng.normal(0, 1, 3) + [0, 0, 10], track=elements))
    return model


def _timed(label: str, call):
    start = time.perf_counter()
    value = call()
    print(f"{label:<44} {time.perf_counter() - start:7.3f} s")
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--images", type=int, default=300)
    parser.add_argument("--points", type=int, default=30000)
    parser.add_argument("--track", type=int, default=10)
    args = parser.parse_args()
    model = _timed("build the synthetic model (not labelgen)", lambda: synthetic_model(args.images, args.points,
                                                                                         args.track))
    with tempfile.TemporaryDirectory() as folder:
        model.write(folder)
        size = sum(path.stat().st_size for path in Path(folder).glob("*.bin"))
        print(f"{args.images} images, {args.points} points, tracks of {args.track}: {size / 1e6:.1f} MB of .bin")
        _timed("  pycolmap.Reconstruction alone", lambda: pycolmap.Reconstruction(folder))
        tables = _timed("  read_binary_tables (walk the .bin files)", lambda: read_binary_tables(Path(folder)))
        _timed("  check_references", lambda: check_references(tables, Path(folder)))
        model = _timed("load_model (walk + check + pycolmap read)", lambda: load_model(Path(folder)))
        lines = [{"name": image.name, "source": {"colmap": ".", "image_id": image_id}}
                 for image_id, image in model.images.items()]
        points = _timed("model_points (MoGe depth check's points)", lambda: model_points(Path(folder), lines))
        print(f"  {sum(len(p) for p in points.values())} observations, "
              f"{sum(p.nbytes for p in points.values()) / 1e6:.1f} MB handed to the shard tasks")
    images = [model.images[k] for k in sorted(model.images)]
    names = [image.name for image in images]
    cover = _timed("Covisibility.of", lambda: Covisibility.of(model, images))
    pairs, _ = _timed("covisible_pairs", lambda: covisible_pairs(cover, names, min_overlap=0.1, max_overlap=1.0,
                                                                 max_scale_ratio=None))
    print(f"  {len(pairs)} pairs with overlap > 0.1")
    scaled, _ = _timed("covisible_pairs, max_scale_ratio 1.5", lambda: covisible_pairs(
        cover, names, min_overlap=0.1, max_overlap=1.0, max_scale_ratio=1.5))
    print(f"  {len(scaled)} pairs with scale ratio <= 1.5")


if __name__ == "__main__":
    main()
