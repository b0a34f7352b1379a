"""Index a MegaDepth v1 tree (+ optional D2-Net / LoFTR scene indices, MoGe-2 folders, segmentations)."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Literal

from ..errors import ConfigError, InputError
from .indexing import IMAGE_SUFFIXES, IndexResult, add_checked
from .input_section import InputConfig
from .manifest import SampleRecord
from .policy import InputPolicy, applied, folder_in_root
from .scene_info import SceneInfo, load_scene_info, scene_of
from .segmentation import SegmentationFolder

MEGADEPTH_DIR = PurePosixPath("phoenix/S6/zl548/MegaDepth_v1")
MEGADEPTH1500_TEST_SCENES = ("0015", "0022")
UNDISTORTED = re.compile(r"(?:^|/)Undistorted_SfM/(?P<scene>[^/]+)/images/(?P<file>[^/]+)$")
DENSE = re.compile(r"(?:^|/)MegaDepth_v1/(?P<scene>[^/]+)/(?P<dense>dense\d+)/imgs/[^/]+$")


class _Tree:
    """Paths of one MegaDepth root, all returned relative to it (posix strings)."""

    def __init__(self, root: Path):
        self.root = root
        self.megadepth = MEGADEPTH_DIR if (root / MEGADEPTH_DIR).is_dir() else None

    def rel(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix()

    def dense_dirs(self, scene: str) -> list[Path]:
        if self.megadepth is None:
            return []
        return sorted((self.root / self.megadepth / scene).glob("dense*"))

    def image_path(self, image: str, depth: str | None) -> str:
        """Map Undistorted_SfM/<scene>/images/<x> to MegaDepth_v1/<scene>/denseN/imgs/<x> (its own name, as
        `x.JPG`), else .../imgs/<stem>.jpg, when that exists (the dense folder of `depth` first); else keep
        the given path."""
        match = UNDISTORTED.search(image)
        if match is None:
            return image
        names = dict.fromkeys((match["file"], f"{PurePosixPath(match['file']).stem}.jpg"))
        dense_dirs = self.dense_dirs(match["scene"])
        if depth is not None:
            depth_dense = PurePosixPath(depth).parent.parent.name
            dense_dirs.sort(key=lambda folder: folder.name != depth_dense)
        for folder in dense_dirs:
            for name in names:
                candidate = folder / "imgs" / name
                if candidate.is_file():
                    return self.rel(candidate)
        return image

    def depth_path(self, depth, image: str, scene: str) -> str | None:
        """A depth path relative to root: kept when it has folders, else (None or a bare file name) looked up
        in the image's dense folder, then in every dense folder of the scene."""
        if depth is not None and "/" in str(depth):
            return str(depth)
        name = PurePosixPath(str(depth)).name if depth is not None else f"{PurePosixPath(image).stem}.h5"
        match = DENSE.search(image)
        dense_dirs = self.dense_dirs(scene)
        if match is not None:
            dense_dirs.sort(key=lambda folder: folder.name != match["dense"])
        for folder in dense_dirs:
            candidate = folder / "depths" / name
            if candidate.is_file():
                return self.rel(candidate)
        return None


def _scene_filter(scenes, exclude_test: bool):
    if scenes and exclude_test:
        raise ConfigError("input.scenes and input.exclude_test both given: choose one",
                          hint="labelgen run: --set input.scenes=null or --set input.exclude_test=false; labelgen "
                               "index megadepth: --scenes or --exclude-test, not both")
    wanted = {str(scene).strip() for scene in scenes} if scenes else None
    return lambda scene: (wanted is None or scene in wanted) and not (exclude_test and
                                                                      scene in MEGADEPTH1500_TEST_SCENES)


def _extras(root: Path, scene: str, stem: str, moge: Path | None, segmentation: dict):
    """(normals entry, segmentation entry) for one image from the optional MoGe and segmentation trees."""
    normals = None
    if moge is not None and (moge / scene / stem).is_dir():
        normals = {"format": "moge", "path": (moge / scene / stem).relative_to(root).as_posix()}
    folder = segmentation.get(scene)
    return normals, (folder.entry(stem) if folder is not None else None)


def _scene_info_files(root: Path, scene_info) -> list[Path]:
    path = Path(scene_info)
    path = path if path.is_absolute() else root / path
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise _no_scene_info(root, path)
    return sorted(path.glob("*.npz"))


def _no_scene_info(root: Path, path: Path) -> ConfigError:
    """The error for a scene_info that is not there: which scene_info folders the root does hold (LoFTR's
    scene_info_0.1_0.7/, megadepth_test_1500_scene_info/, one level down too), else whether it is a MegaDepth
    root at all."""
    found = sorted(folder.relative_to(root).as_posix() for pattern in ("*scene_info*", "*/*scene_info*")
                   for folder in root.glob(pattern) if folder.is_dir() and folder != path)
    if found:
        hint = (f"{root} holds {', '.join(f + '/' for f in found[:3])}: labelgen run: --set input.scene_info="
                f"{found[0]}; labelgen index megadepth: --scene-info {found[0]}")
    elif not (root / MEGADEPTH_DIR).is_dir():
        hint = f"{root} holds no {MEGADEPTH_DIR} either: is --root the folder that holds phoenix/?"
    else:
        hint = "labelgen run: --set input.scene_info=PATH; labelgen index megadepth: --scene-info PATH"
    return ConfigError("no such scene_info folder or file", path=path, kind="missing_scene_info", hint=hint)


def _records_from_scene_info(info: SceneInfo, tree: _Tree, scene: str, rel_info: str):
    """(record, index) for each entry with an image path; K and pose may still be None."""
    for index, image in enumerate(info.image_paths):
        if image is None:
            continue
        depth = info.depth_paths[index]
        image_rel = tree.image_path(str(image), str(depth) if depth is not None and "/" in str(depth) else None)
        yield SampleRecord(name=f"{scene}/{PurePosixPath(image_rel).stem}", image=image_rel, K=info.intrinsics[index],
                           depth=tree.depth_path(depth, image_rel, scene), depth_format="h5",
                           pose=info.poses[index], source={"scene_info": rel_info, "layout": info.layout,
                                                           "index": index}), index


def _walk_records(tree: _Tree, keep):
    """Records from MegaDepth_v1/<scene>/dense*/imgs/*, without intrinsics (the tree holds none)."""
    for scene_dir in sorted(p for p in (tree.root / tree.megadepth).iterdir() if p.is_dir()):
        if not keep(scene_dir.name):
            continue
        for dense in tree.dense_dirs(scene_dir.name):
            for image in sorted((dense / "imgs").glob("*")):
                if image.suffix.lower() in IMAGE_SUFFIXES:
                    depth = dense / "depths" / f"{image.stem}.h5"
                    yield SampleRecord(name=f"{scene_dir.name}/{image.stem}", image=tree.rel(image), K=None,
                                       depth=tree.rel(depth) if depth.is_file() else None, depth_format="h5",
                                       source={"walk": tree.rel(dense)})


def index_megadepth(root, *, scene_info=None, scenes=None, exclude_test: bool = False, trust_pickle: bool = False,
                    moge=None, segmentation=None, seg_index_base: int | None = None,
                    min_overlap: float = 0.0, require_depth: bool = True,
                    policy: InputPolicy | None = None) -> IndexResult:
    """Index a MegaDepth v1 tree under `root` into records, pairs and problems.

    scene_info: a folder (or one file) of D2-Net / LoFTR npz indices, relative to root or absolute; they give
    K, poses and pairs. Without it the tree is walked, and every sample is a "no_intrinsics" problem.
    scenes / exclude_test: restrict to these scene ids / leave out MegaDepth-1500's test scenes 0015, 0022.
    moge: folder of MoGe-2 outputs <scene>/<stem>/ used as normals; segmentation: folder of <scene>/ segmentation
    folders (see SegmentationFolder). Both relative to root or absolute, inside root.
    require_depth=False keeps samples whose depth map is absent (for evaluation: LoFTR's MegaDepth-1500 test
    download holds images only).
    Files must be regular files inside root within policy's pixel limit (labelgen.io.policy).
    """
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"data root {root} is not a folder")
    with applied(policy, root):
        return _index(root, scene_info, keep=_scene_filter(scenes, exclude_test), trust_pickle=trust_pickle,
                      moge_dir=_extras_folder(root, moge, "moge"),
                      seg_root=_extras_folder(root, segmentation, "segmentation"),
                      seg_index_base=seg_index_base, min_overlap=min_overlap, require_depth=require_depth)


def _extras_folder(root: Path, folder, key: str) -> Path | None:
    """input.moge / input.segmentation as a folder under root; ConfigError when it is not one (a missing
    folder would silently give every sample normals from depth, or no semantic label)."""
    path = folder_in_root(root, folder, key, "megadepth")
    if path is not None and not path.is_dir():
        raise ConfigError(f"input.{key} {str(folder)!r} is not a folder under the data root {root}", path=path,
                          hint=f"give the folder relative to the data root, or none: labelgen run: --set "
                               f"input.{key}=DIR or --set input.{key}=null; labelgen index megadepth: --{key} DIR "
                               f"or leave it out")
    return path


def _index(root: Path, scene_info, *, keep, trust_pickle: bool, moge_dir: Path | None, seg_root: Path | None,
           seg_index_base: int | None, min_overlap: float, require_depth: bool) -> IndexResult:
    tree, result = _Tree(root), IndexResult()
    seg_folders: dict[str, SegmentationFolder] = {}

    def extras_for(record: SampleRecord, scene: str) -> SampleRecord:
        if seg_root is not None and scene not in seg_folders:
            seg_folders[scene] = SegmentationFolder(seg_root / scene, root, seg_index_base)
        record.normals, record.segmentation = _extras(root, scene, PurePosixPath(record.name).name, moge_dir,
                                                      seg_folders)
        return record

    seen: set[str] = set()
    if scene_info is None:
        if tree.megadepth is None:
            raise ConfigError(f"no {MEGADEPTH_DIR} folder under the data root", path=root,
                              kind="not_megadepth", hint="give the --root that holds phoenix/, or a scene_info: "
                              "labelgen run: --set input.scene_info=PATH; labelgen index megadepth: --scene-info PATH")
        for record in _walk_records(tree, keep):
            scene = record.name.split("/")[0]
            if record.name in seen:
                result.add_problem(InputError(f"{record.name} appears in several dense folders; the first is kept",
                                              path=root / record.image, kind="duplicate_image"), record.name)
                continue
            seen.add(record.name)
            add_checked(result, root, extras_for(record, scene))  # every one fails, at the latest for K
        return result

    for info_path in _scene_info_files(root, scene_info):
        scene = scene_of(info_path)
        if not keep(scene):
            continue
        try:
            info = load_scene_info(info_path, trust_pickle=trust_pickle, min_overlap=min_overlap)
        except InputError as err:
            if err.kind == "untrusted_pickle":
                raise  # a decision for the whole run, not a per-file problem
            result.add_problem(err)
            continue
        rel_info = info_path.relative_to(root).as_posix() if info_path.is_relative_to(root) else str(info_path)
        names = {}
        for record, index in _records_from_scene_info(info, tree, scene, rel_info):
            names[index] = record.name
            if record.name in seen:
                continue
            seen.add(record.name)
            add_checked(result, root, extras_for(record, scene), require_depth=require_depth)
        result.pairs.extend((names[i], names[j], overlap) for i, j, overlap in info.pairs
                            if i in names and j in names)
    result.keep_pairs_between_records()
    return result


@dataclass(frozen=True)
class MegaDepthInput(InputConfig):
    """input.* of kind megadepth (see index_megadepth)."""

    scene_info: str | None = None       # D2-Net / LoFTR npz folder
    trust_pickle: bool = False          # allow loading scene_info object arrays (pickle)
    scenes: list[str] | None = None
    exclude_test: bool = False          # leave out MegaDepth-1500's scenes 0015 and 0022
    moge: str | None = None             # folder of MoGe-2 outputs <scene>/<stem>/
    segmentation: str | None = None     # folder of per-scene segmentations
    seg_index_base: Literal[0, 1] | None = None   # semantic-PNG convention: 1 (ADE, 0 = void) or 0
    allow_missing_depth: bool = False   # keep images without a depth map (MoGe-2's depth labels them: teachers.*)


def index_megadepth_input(cfg: MegaDepthInput, out_dir: Path) -> tuple[Path, IndexResult]:
    root = Path(cfg.root)
    return root, index_megadepth(root, scene_info=cfg.scene_info, scenes=cfg.scenes, exclude_test=cfg.exclude_test,
                                 trust_pickle=cfg.trust_pickle, moge=cfg.moge, segmentation=cfg.segmentation,
                                 seg_index_base=cfg.seg_index_base, min_overlap=cfg.min_overlap,
                                 require_depth=not cfg.allow_missing_depth, policy=cfg.policy())
