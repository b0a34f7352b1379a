"""`labelgen index megadepth|folder|colmap`: turn real input trees into plain JSON-lines manifests."""
from __future__ import annotations

import argparse

from ..errors import ConfigError, record_line
from .colmap import index_colmap
from .folder import index_folder
from .indexing import IndexResult
from .megadepth import MEGADEPTH1500_TEST_SCENES, index_megadepth
from .policy import DEFAULT_MAX_PIXELS, InputPolicy

MEGADEPTH_HELP = """\
Layout: ROOT/phoenix/S6/zl548/MegaDepth_v1/<scene>/dense*/{imgs/<stem>.jpg, depths/<stem>.h5}.
Intrinsics, poses and pairs come from --scene-info: D2-Net scene_info/<scene>.npz or LoFTR
scene_info_0.1_0.7/<scene>_<k>.npz files (detected by their keys), npz archives or LoFTR's pickled dicts.
They need pickle, hence --trust-pickle; the manifest written is plain JSON and is read later without pickle.
Pairs are written as listed, a pair listed twice included (an evaluation counts each entry); a labelgen run
dataset keeps each pair once."""

FOLDER_HELP = """\
Layout (matched by file stem): ROOT/images/<stem>.jpg|png; ROOT/depth/<stem>.h5|npy|npz|exr|png (16-bit mm);
optional ROOT/normals/<stem>.npy|npz|png (MoGe-encoded), ROOT/moge/<stem>/ (MoGe-2 output folder),
ROOT/segmentation/ (COCO panoptic <stem>.png + one .json; detectron2 <stem>.npz + vocabulary.txt; semantic
<stem>.png + vocabulary.txt with --seg-index-base), ROOT/cameras.json {stem: {"K": [[..]], "pose": [[..]]}},
ROOT/pairs.txt ("stem_i stem_j [overlap]"; a name with spaces in double quotes).
Every file must resolve inside ROOT (symlinks included) unless --allow-outside-root."""

COLMAP_HELP = """\
Layout (folders relative to ROOT): --sparse, a COLMAP model (cameras, images, points3D as .bin or .txt; read
with pycolmap); --images, the images under the names the model gives; --depth (default stereo/depth_maps when
it exists), depth maps NAME.geometric.bin, else NAME.photometric.bin (COLMAP MVS), or STEM.h5 / STEM.npy.
Cameras must be undistorted (PINHOLE, SIMPLE_PINHOLE, or zero distortion; no fisheye); images of a distorted
camera are left out as distorted_camera. Pairs come from shared 3D points (D2-Net's overlap and scale ratio).
A model without MVS depth: --allow-missing-depth keeps its images (depth null) for labelgen eval pose, or for
labelgen run with MoGe-2's depth (teachers.normals.model=moge).
MegaDepth without its pickled scene_info: --sparse Undistorted_SfM/<scene>/sparse --images
phoenix/S6/zl548/MegaDepth_v1/<scene>/dense0/imgs --depth .../dense0/depths --scene <scene>."""


def _scene_list(text: str) -> list[str]:
    return [scene.strip() for scene in text.split(",") if scene.strip()]


def register(subparsers) -> None:
    index = subparsers.add_parser("index", help="index real input files into a manifest (JSON lines)")
    kinds = index.add_subparsers(dest="index_kind", required=True)

    megadepth = kinds.add_parser("megadepth", help="index a MegaDepth v1 tree", description=MEGADEPTH_HELP,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    megadepth.add_argument("--root", required=True, help="folder that holds phoenix/ (and scene indices)")
    megadepth.add_argument("--scene-info", help="folder (or one file) of D2-Net / LoFTR npz scene indices")
    which = megadepth.add_mutually_exclusive_group()
    which.add_argument("--scenes", type=_scene_list, help="comma-separated scene ids, e.g. 0001,0002")
    which.add_argument("--exclude-test", action="store_true",
                       help=f"leave out the MegaDepth-1500 test scenes {', '.join(MEGADEPTH1500_TEST_SCENES)}")
    megadepth.add_argument("--trust-pickle", action="store_true",
                           help="allow unpickling scene_info files (npz object arrays, LoFTR's pickled dicts; trusted "
                                "files only)")
    megadepth.add_argument("--moge", help="folder of MoGe-2 outputs <scene>/<stem>/ used as normals")
    megadepth.add_argument("--segmentation", help="folder of per-scene segmentation folders <scene>/")
    megadepth.add_argument("--seg-index-base", type=int, choices=(0, 1),
                           help="index base of semantic label PNGs (ADE20K SceneParsing: 1)")
    megadepth.add_argument("--min-overlap", type=float, default=0.0, help="keep pairs with overlap above this")
    megadepth.add_argument("--allow-missing-depth", action="store_true",
                           help="keep images without a depth map (evaluation manifests, e.g. MegaDepth-1500)")
    megadepth.add_argument("--out", required=True, help="manifest to write, FILE.jsonl")
    _policy_arguments(megadepth)
    megadepth.set_defaults(func=_run_megadepth)

    folder = kinds.add_parser("folder", help="index your own folder of images + depth", description=FOLDER_HELP,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    folder.add_argument("--root", required=True)
    folder.add_argument("--seg-index-base", type=int, choices=(0, 1),
                        help="index base of semantic label PNGs (ADE20K SceneParsing: 1)")
    folder.add_argument("--out", required=True, help="manifest to write, FILE.jsonl")
    _policy_arguments(folder)
    folder.set_defaults(func=_run_folder)

    colmap = kinds.add_parser("colmap", help="index a COLMAP reconstruction (your SfM, or MegaDepth's)",
                              description=COLMAP_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    colmap.add_argument("--root", required=True, help="data root; the folders below are relative to it")
    colmap.add_argument("--sparse", default="sparse", help="model folder (default sparse)")
    colmap.add_argument("--images", default="images", help="image folder (default images)")
    colmap.add_argument("--depth", help="depth map folder (default stereo/depth_maps when it exists)")
    colmap.add_argument("--scene", help="name samples <scene>/<stem> (MegaDepth: the scene id)")
    colmap.add_argument("--min-overlap", type=float, default=0.0, help="keep pairs with overlap above this")
    colmap.add_argument("--max-overlap", type=float, default=1.0, help="keep pairs with overlap up to this")
    colmap.add_argument("--max-scale-ratio", type=float, help="keep pairs whose D2-Net scale ratio is up to this")
    colmap.add_argument("--allow-missing-depth", action="store_true",
                        help="keep images without a depth map (no MVS: relative-pose evaluation, or MoGe-2's depth "
                             "in labelgen run)")
    colmap.add_argument("--out", required=True, help="manifest to write, FILE.jsonl")
    _policy_arguments(colmap)
    colmap.set_defaults(func=_run_colmap)


def _policy_arguments(parser) -> None:
    parser.add_argument("--max-pixels", type=int, default=DEFAULT_MAX_PIXELS,
                        help=f"largest H x W of any input file, read from its header (default {DEFAULT_MAX_PIXELS})")
    parser.add_argument("--allow-outside-root", action="store_true",
                        help="also read files that resolve outside --root (data symlinked in on purpose)")


def _policy(args) -> InputPolicy:
    if args.max_pixels < 1:
        raise ConfigError(f"--max-pixels must be >= 1, got {args.max_pixels}")
    return InputPolicy(allow_outside_root=args.allow_outside_root, max_pixels=args.max_pixels)


def _run_megadepth(args) -> int:
    result = index_megadepth(args.root, scene_info=args.scene_info, scenes=args.scenes,
                             exclude_test=args.exclude_test, trust_pickle=args.trust_pickle, moge=args.moge,
                             segmentation=args.segmentation, seg_index_base=args.seg_index_base,
                             min_overlap=args.min_overlap, require_depth=not args.allow_missing_depth,
                             policy=_policy(args))
    return _report(result, args.out)


def _run_folder(args) -> int:
    return _report(index_folder(args.root, seg_index_base=args.seg_index_base, policy=_policy(args)), args.out)


def _run_colmap(args) -> int:
    return _report(index_colmap(args.root, sparse_dir=args.sparse, images=args.images, depth=args.depth,
                                scene=args.scene, min_overlap=args.min_overlap, max_overlap=args.max_overlap,
                                max_scale_ratio=args.max_scale_ratio, require_depth=not args.allow_missing_depth,
                                policy=_policy(args)), args.out)


def _report(result: IndexResult, out) -> int:
    """Write the three files, print the summary; exit 1 when no usable sample was found."""
    written = result.write(out)
    counts = result.problem_counts()
    by_kind = ", ".join(f"{kind} {count}" for kind, count in counts.items()) or "none"
    print(f"samples: {len(result.records)}  pairs: {result.pairs_summary()}  problems: {len(result.problems)} ({by_kind})")
    without = sum(record.depth is None for record in result.records)
    if without:
        print(f"{without} of {len(result.records)} samples have no depth map (depth null in the manifest): "
              "labelgen eval pose needs none; labelgen run labels them with MoGe-2's depth "
              "(teachers.normals.model=moge)")
    print("wrote " + ", ".join(str(path) for path in written))
    if not result.records:
        why = f"the first problem: {record_line(result.problems[0])}" if result.problems else "the input names none"
        print(f"no usable sample found; {why}")
        return 1
    return 0
