"""Tiny fixtures in the real layouts (docs/formats.md), written by the tests themselves."""
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

MEGADEPTH = Path("phoenix/S6/zl548/MegaDepth_v1")


def write_jpg(path: Path, hw=(16, 24), seed=0) -> np.ndarray:
    """Random RGB image written as JPEG; returns the RGB array."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rgb = np.random.default_rng(seed).integers(0, 255, (*hw, 3), dtype=np.uint8)
    cv2.imwrite(str(path), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    return rgb


def write_h5(path: Path, depth: np.ndarray, dataset="depth") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as out:
        out.create_dataset(dataset, data=depth.astype(np.float32), compression="gzip", chunks=(8, 8))


def write_colmap_array(path: Path, array: np.ndarray) -> None:
    """A map as COLMAP's scripts/python/read_write_dense.py write_array writes it: "W&H&C&", then the
    (W, H, C) transpose flattened in column-major (Fortran) order as float32."""
    path.parent.mkdir(parents=True, exist_ok=True)
    array = array[..., None] if array.ndim == 2 else array
    height, width, channels = array.shape
    path.write_text(f"{width}&{height}&{channels}&")
    with open(path, "ab") as out:
        np.transpose(array, (1, 0, 2)).reshape(-1, order="F").astype("<f4").tofile(out)


def object_array(items) -> np.ndarray:
    array = np.empty(len(items), dtype=object)
    for k, item in enumerate(items):
        array[k] = item
    return array


def K_for(hw) -> np.ndarray:
    H, W = hw
    return np.array([[20.0, 0, W / 2], [0, 20.0, H / 2], [0, 0, 1]])


@pytest.fixture
def megadepth_root(tmp_path):
    """Two scenes 0001 (D2-Net index, images under Undistorted_SfM paths) and 0015 (two LoFTR files), three
    images each, 16x24; 0001/c has no depth; depth 2.0 everywhere."""
    hw = (16, 24)
    for scene in ("0001", "0015"):
        for k, stem in enumerate("abc"):
            write_jpg(tmp_path / MEGADEPTH / scene / "dense0" / "imgs" / f"{stem}.jpg", hw, seed=k)
            if not (scene == "0001" and stem == "c"):
                write_h5(tmp_path / MEGADEPTH / scene / "dense0" / "depths" / f"{stem}.h5", np.full(hw, 2.0))
    K = K_for(hw)
    (tmp_path / "scene_info").mkdir()
    np.savez(tmp_path / "scene_info" / "0001.npz",
             image_paths=object_array([f"Undistorted_SfM/0001/images/{s}.jpg" for s in "abc"] + [None]),
             depth_paths=object_array([f"{MEGADEPTH.as_posix()}/0001/dense0/depths/a.h5", None, None, None]),
             intrinsics=object_array([K, K, K, None]), poses=object_array([np.eye(4)] * 3 + [None]),
             overlap_matrix=np.array([[-1, 0.5, 0.2, -1], [0.4, -1, -1, -1], [0.3, -1, -1, -1], [-1] * 4]),
             scale_ratio_matrix=np.ones((4, 4)), angles=np.zeros((4, 4)), n_points3D=np.zeros(4),
             points3D_id_to_2D=object_array([{}] * 4), points3D_id_to_ndepth=object_array([{}] * 4))
    loftr = tmp_path / "scene_info_0.1_0.7"
    loftr.mkdir()
    paths = [f"{MEGADEPTH.as_posix()}/0015/dense0/imgs/{s}.jpg" for s in "abc"]
    for k, (pair, depths) in enumerate([((0, 1), ["a.h5", "b.h5", "c.h5"]), ((2, 1), [None, None, None])]):
        np.savez(loftr / f"0015_{k}.npz", image_paths=object_array(paths), depth_paths=object_array(depths),
                 intrinsics=object_array([K] * 3), poses=object_array([np.eye(4)] * 3),
                 pair_infos=object_array([(pair, 0.3 + 0.1 * k, np.zeros((0, 2)))]))
    return tmp_path
