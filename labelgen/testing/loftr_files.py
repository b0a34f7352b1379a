"""Scene_info files in the form LoFTR ships them (assets/megadepth_test_1500_scene_info/*.npz,
megadepth_indices/scene_info_0.1_0.7/*.npz): not zip archives but a dict pickled (protocol 4) into a file
named .npz, which LoFTR reads with np.load(path, allow_pickle=True). No copy of the real files can ship, so
tests write their own this way."""
from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

LOFTR_PICKLE_PROTOCOL = 4


def write_pickled_scene_info(path, *, image_paths, depth_paths, intrinsics, poses, pair_infos) -> Path:
    """pickle.dump(dict(image_paths=..., depth_paths=..., intrinsics=..., poses=..., pair_infos=...)) into
    `path`. pair_infos: ((i, j), overlap, central_matches) rows; image_paths may hold None (an image with no
    pose), and so may the other lists at that index."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    info = {"image_paths": image_paths, "depth_paths": depth_paths, "intrinsics": intrinsics, "poses": poses,
            "pair_infos": pair_infos}
    with open(path, "wb") as out:
        pickle.dump(info, out, protocol=LOFTR_PICKLE_PROTOCOL)
    return path


def pickle_scene_infos(folder) -> list[Path]:
    """Rewrite every npz scene_info under `folder` (a LoFTR-layout npz of object arrays, as the demo writes)
    as LoFTR's pickled dict: arrays kept as object arrays, pair_infos as a list of tuples."""
    paths = sorted(Path(folder).glob("*.npz"))
    for path in paths:
        with np.load(path, allow_pickle=True) as data:
            arrays = {key: data[key] for key in data.files}
        pair_infos = [tuple(row) for row in arrays.pop("pair_infos")]
        write_pickled_scene_info(path, pair_infos=pair_infos, **arrays)
    return paths
