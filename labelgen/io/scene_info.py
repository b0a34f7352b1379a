"""Scene indices with intrinsics, poses and pairs: D2-Net `scene_info/<scene>.npz` and LoFTR
`scene_info_0.1_0.7/<scene>_<k>.npz`, `megadepth_test_1500_scene_info/*.npz`. A file is either an npz archive
of object arrays or (LoFTR's) a pickled dict under a .npz name; reading either needs pickle."""
from __future__ import annotations

import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files.regular import regular_file
from .manifest import valid_overlap

COMMON_KEYS = ("image_paths", "depth_paths", "intrinsics", "poses")
PICKLE_RISK = ("scene_info npz files store object arrays, which numpy can only load by unpickling, and a pickle "
               "can run arbitrary code")
PICKLED_DICT_RISK = ("this scene_info is a pickled dict (as LoFTR's files are), and unpickling a file can run "
                     "arbitrary code")
PICKLE_PROTO = 0x80  # the PROTO opcode that starts a pickle of protocol 2 and above


@dataclass
class SceneInfo:
    """One scene index. Lists are indexed like the npz arrays; entries may be None.

    pairs: (i, j, overlap), indices into image_paths: i < j from a D2-Net overlap matrix; from LoFTR's
    pair_infos as listed (order and repeated entries kept).
    """

    path: Path
    layout: str  # "d2net" | "loftr"
    image_paths: list
    depth_paths: list
    intrinsics: list
    poses: list
    pairs: list[tuple[int, int, float]]


def scene_of(path) -> str:
    """Scene id of a scene_info file: "0015" for 0015.npz (D2-Net) and 0015_0.1_0.3.npz (LoFTR)."""
    return Path(path).stem.split("_")[0]


def _open(path: Path, trust_pickle: bool) -> dict:
    """The scene_info's arrays by key, from an npz (zip) archive or a pickled dict (LoFTR's files)."""
    regular_file(path, what="scene_info file", missing_kind="missing_scene_info")
    try:
        with open(path, "rb") as handle:
            head = handle.read(2)
    except OSError as err:
        raise InputError(f"cannot read scene_info: {err.strerror or err}", path=path,
                         kind="unreadable_scene_info") from None
    if zipfile.is_zipfile(path):
        return _open_npz(path, trust_pickle)
    if len(head) == 2 and head[0] == PICKLE_PROTO and 2 <= head[1] <= pickle.HIGHEST_PROTOCOL:
        return _open_pickled_dict(path, trust_pickle)
    # else np.load(allow_pickle=True) would take any other file for a pickle
    raise InputError("neither an npz (zip) archive nor a pickled dict (the two forms of a scene_info file)",
                     path=path, kind="unreadable_scene_info")


def _refuse_pickle(path: Path, risk: str) -> InputError:
    return InputError(
        f"{risk}; refusing to load it", path=path, kind="untrusted_pickle",
        hint="only for files from a source you trust: labelgen run: --set input.trust_pickle=true; labelgen "
             "index megadepth: --trust-pickle; the manifest either writes is plain JSON, so later runs read it "
             "without pickle and can share it")


def _open_npz(path: Path, trust_pickle: bool) -> dict:
    try:
        with np.load(path, allow_pickle=False) as probe:
            probe["image_paths"]  # object arrays refuse to load here
        needs_pickle = False
    except ValueError:
        needs_pickle = True
    except KeyError:
        raise InputError("scene_info has no 'image_paths' array", path=path, kind="bad_scene_info") from None
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        raise InputError(f"cannot read scene_info npz: {err}", path=path, kind="unreadable_scene_info") from None
    if needs_pickle and not trust_pickle:
        raise _refuse_pickle(path, PICKLE_RISK)
    try:
        with np.load(path, allow_pickle=needs_pickle) as data:
            return {key: data[key] for key in data.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as err:
        raise InputError(f"cannot read scene_info npz: {err}", path=path, kind="unreadable_scene_info") from None


def _open_pickled_dict(path: Path, trust_pickle: bool) -> dict:
    """A scene_info written with pickle.dump(dict, f) into a .npz-named file, as LoFTR's are (numpy's
    np.load(allow_pickle=True) unpickles a file that is neither zip nor .npy)."""
    if not trust_pickle:
        raise _refuse_pickle(path, PICKLED_DICT_RISK)
    try:
        with open(path, "rb") as handle:
            data = pickle.load(handle)
    except Exception as err:  # noqa: BLE001 - unpickling raises anything a truncated or foreign pickle gives
        raise InputError(f"cannot unpickle scene_info: {type(err).__name__}: {err}", path=path,
                         kind="unreadable_scene_info") from None
    if not isinstance(data, dict):
        raise InputError(f"a pickled {type(data).__name__}, not the dict of arrays a scene_info is", path=path,
                         kind="bad_scene_info")
    if "image_paths" not in data:
        raise InputError("scene_info has no 'image_paths' entry", path=path, kind="bad_scene_info")
    return data


def _d2net_pairs(overlap_matrix: np.ndarray, min_overlap: float) -> list[tuple[int, int, float]]:
    """i < j pairs from a D2-Net overlap matrix (-1 = none); the two directed overlaps are combined by min."""
    matrix = np.asarray(overlap_matrix, np.float64)
    both = (matrix >= 0) & (matrix.T >= 0)
    symmetric = np.where(both, np.minimum(matrix, matrix.T), np.maximum(matrix, matrix.T))
    i, j = np.nonzero(np.triu(symmetric > min_overlap, k=1))
    return [(int(a), int(b), float(symmetric[a, b])) for a, b in zip(i, j)]


def _loftr_pairs(pair_infos, min_overlap: float, path: Path) -> list[tuple[int, int, float]]:
    """LoFTR's pair_infos rows ((i, j), overlap, central_matches) as listed: order and repeats kept, since
    an evaluation (MegaDepth-1500) counts every listed entry with image i as the first of the pair."""
    pairs = []
    for row in pair_infos:
        try:
            (i, j), overlap = row[0], float(row[1])
        except (TypeError, ValueError, IndexError):
            raise InputError("pair_infos rows must be ((i, j), overlap, central_matches)", path=path,
                             kind="bad_scene_info") from None
        if overlap > min_overlap:
            pairs.append((int(i), int(j), overlap))
    return pairs


def load_scene_info(path, *, trust_pickle: bool = False, min_overlap: float = 0.0) -> SceneInfo:
    """Read a D2-Net or LoFTR scene index (detected by its keys). Pairs with overlap <= min_overlap are dropped.

    Raises InputError kind "untrusted_pickle" unless trust_pickle, "unreadable_scene_info", "bad_scene_info".
    """
    path = Path(path)
    data = _open(path, trust_pickle)
    missing = [key for key in COMMON_KEYS if key not in data]
    if "pair_infos" in data:
        layout, pairs = "loftr", _loftr_pairs(data["pair_infos"], min_overlap, path)
    elif "overlap_matrix" in data:
        layout, pairs = "d2net", _d2net_pairs(data["overlap_matrix"], min_overlap)
    else:
        missing.append("pair_infos (LoFTR) or overlap_matrix (D2-Net)")
    if missing:
        raise InputError(f"scene_info lacks {missing}", path=path, kind="bad_scene_info",
                         hint="expected a D2-Net scene_info or LoFTR scene_info_0.1_0.7 npz")
    try:
        lists = {key: list(data[key]) for key in COMMON_KEYS}
    except TypeError:   # a pickled dict may hold anything under a key
        raise InputError(f"scene_info's {', '.join(COMMON_KEYS)} must each be a list or 1-d array", path=path,
                         kind="bad_scene_info") from None
    n = len(lists["image_paths"])
    if any(len(values) != n for values in lists.values()):
        raise InputError("image_paths, depth_paths, intrinsics and poses differ in length", path=path,
                         kind="bad_scene_info")
    if any(not (0 <= i < n and 0 <= j < n) for i, j, _ in pairs):
        raise InputError(f"pairs index images outside 0..{n - 1}", path=path, kind="bad_scene_info")
    bad = [(i, j, overlap) for i, j, overlap in pairs if not valid_overlap(overlap)]
    if bad:
        raise InputError(f"{len(bad)} pair overlap(s) outside [0, 1], e.g. images {bad[0][0]}, {bad[0][1]}: "
                         f"{bad[0][2]}", path=path, kind="bad_scene_info",
                         hint="an overlap is the fraction of shared points; regenerate the scene index")
    return SceneInfo(path=path, layout=layout, pairs=pairs, **lists)
