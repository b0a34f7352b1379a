"""`labelgen train`, `labelgen export-features` and `labelgen export-model`."""
from __future__ import annotations

import contextlib
import json
import os
import sys
from pathlib import Path

from ..errors import ConfigError, LabelgenError, SchemaError


def _device(name: str, placement=None):
    """The torch device of --device; data-parallel, rank LOCAL_RANK of a node takes its cuda:LOCAL_RANK."""
    import torch

    from ..device import resolve_device

    if placement is not None and placement.size > 1 and name.startswith("cuda:"):
        raise ConfigError(f"--device {name} in a run of {placement.size} ranks would put every rank of a node on "
                          "one GPU", hint="pass --device cuda (or auto): each rank takes cuda:LOCAL_RANK",
                          kind="bad_value")
    device = torch.device(resolve_device(name, placement.local_rank if placement is not None else 0))
    if placement is not None and placement.size > 1 and device.type == "cuda" and device.index is None:
        device = torch.device("cuda", 0)  # the one GPU this task sees (srun --gpus-per-task): DDP needs its index
    return device


def register(subparsers) -> None:
    train = subparsers.add_parser("train", help="train GESS on labelgen shards",
                                  description="Train GESS (MLSNet, UTCF, SDAK, five losses) from labelgen output.")
    train.add_argument("--data", type=Path, help="labelgen output directory (shards + pairs); required to train")
    train.add_argument("--config", type=Path, help="training YAML (default: built-in = pipelines/train_gess.yaml)")
    train.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                       help="override a config value, e.g. --set data.crop=256 (repeatable)")
    train.add_argument("--device", default="auto", help="auto, cpu or cuda[:N] (default auto)")
    length = train.add_mutually_exclusive_group()
    length.add_argument("--steps", type=int, help="total optimiser steps")
    length.add_argument("--epochs", type=int, help="total epochs over the pairs")
    train.add_argument("--run-dir", type=Path, help="checkpoints, logs, plot and TensorBoard files go here; "
                                                    "required to train")
    train.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoints/last.pt")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(func=run_train)
    actions = train.add_subparsers(dest="train_action", metavar="plot RUN_DIR")
    plot = actions.add_parser("plot", help="redraw RUN_DIR/losses.png from its loss log (also while it trains)",
                              description="Plot a run's loss terms (and validation total) to RUN_DIR/losses.png.")
    plot.add_argument("plot_run", type=Path, metavar="RUN_DIR")
    plot.set_defaults(func=run_plot)

    export = subparsers.add_parser("export-features", help="keypoints + descriptors of images to HDF5",
                                   description="Run a trained GESS checkpoint (or OpenCV's SIFT / ORB) on images; "
                                               "write features to HDF5 in labelgen's or hloc's layout, and "
                                               "optionally hloc's matches.h5 for a pair list.")
    which = export.add_mutually_exclusive_group(required=True)
    which.add_argument("--checkpoint", type=Path, help="a GESS training checkpoint")
    which.add_argument("--extractor", choices=("sift", "orb"), help="an OpenCV baseline instead of a checkpoint")
    export.add_argument("--images", required=True, type=Path,
                        help="a folder (a COLMAP model's, a folder layout's or a MegaDepth tree's images when it is "
                             "one, else every image under it), a manifest .jsonl, or a text file of image paths")
    export.add_argument("--root", type=Path, help="data root of a manifest's image paths (default: its folder)")
    export.add_argument("--out", required=True, type=Path, help="output .h5")
    export.add_argument("--layout", choices=("labelgen", "hloc"), default="labelgen",
                        help="labelgen's (default) or hloc's features.h5 layout (docs/formats.md)")
    export.add_argument("--top-k", "--max-keypoints", dest="top_k", type=int, default=2048,
                        help="keypoints per image (default 2048)")
    export.add_argument("--nms", type=int, default=4, help="non-maximum suppression radius in px (default 4)")
    export.add_argument("--resize", type=int, metavar="LONG_SIDE",
                        help="scale images down to this long side first (default: stored size)")
    export.add_argument("--batch-size", type=int, default=1, help="same-size images per forward pass (default 1)")
    export.add_argument("--device", default="auto")
    export.add_argument("--pairs", type=Path, help="hloc's pair list (name0 name1 a line) to match into --matches")
    export.add_argument("--matches", type=Path, help="hloc's matches.h5 to write for --pairs")
    export.add_argument("--matcher", default="mnn", help="mnn (default) or ratio:R, as labelgen eval's")
    export.add_argument("--no-progress", action="store_true")
    export.set_defaults(func=run_export)

    ship = subparsers.add_parser("export-model", help="a GESS checkpoint as ONNX or TorchScript (no labelgen needed)",
                                 description="Write a GESS checkpoint with its keypoint selection (pad to 8, NMS, "
                                             "top-k) as one ONNX or TorchScript file: image (B,3,H,W) RGB in [0,1] "
                                             "-> keypoints (B,K,2), scores (B,K) (-1: padding), descriptors (B,K,D).")
    ship.add_argument("checkpoint", type=Path, metavar="CKPT")
    ship.add_argument("--format", required=True, choices=("onnx", "torchscript"), dest="model_format")
    ship.add_argument("--out", required=True, type=Path, help="output file (.onnx, .pt)")
    ship.add_argument("--size", type=int, nargs=2, metavar=("H", "W"),
                      help="a fixed image size (default: any size, the batch too)")
    ship.add_argument("--top-k", type=int, default=2048, help="keypoints per image, K (default 2048)")
    ship.add_argument("--nms", type=int, default=4, help="non-maximum suppression radius in px (default 4)")
    ship.set_defaults(func=run_export_model)


def _config(args):
    from .train_recipe import load_config

    saved = args.run_dir / "config.yaml"
    base = args.config or (saved if args.resume and saved.is_file() else None)
    overrides = list(args.set)
    if args.steps is not None:
        overrides.append(f"train.steps={args.steps}")
    if args.epochs is not None:
        overrides += [f"train.epochs={args.epochs}", "train.steps=null"]
    return load_config(base, overrides)


def _describe_start(config, total_steps, device, ranks: int = 1, resumed_note: str = "") -> str:
    from .train_recipe import micro_batch

    b, crop = config.train.batch_size, config.data.crop
    length = f"{total_steps} steps" if total_steps else f"{config.train.epochs} epoch(s)"
    small = " (CPU-sized: --set data.crop=256 --set train.batch_size=2)" if device.type == "cpu" else ""
    where = f"{ranks} ranks ({device.type}, {b // ranks} pairs each)" if ranks > 1 else str(device)
    if config.train.grad_accum > 1:
        where += f" in {config.train.grad_accum} micro-batches of {micro_batch(config.train, ranks)}"
    return f"labelgen train: {length} of {b} pairs ({2 * b} crops of {crop} x {crop} px) on {where}{small}" \
           f"{resumed_note}"


def _resumed_note(run_dir: Path, config, ranks: int) -> str:
    """What changed for BatchNorm since the checkpoint to resume: its per-rank batch, when the number of ranks
    did ('' when it did not; a checkpoint from before data-parallel training had one rank)."""
    from .checkpoint import load_checkpoint
    from .loop import checkpoint_path

    path = checkpoint_path(run_dir)
    if not path.is_file():  # the trainer's resume says there is nothing to resume
        return ""
    before = int(load_checkpoint(path).get("ranks", 1))
    if before == ranks:
        return ""
    b = config.train.batch_size
    return (f"; resumed from {before} rank(s) to {ranks}: {b // before} -> {b // ranks} pairs per rank, so "
            "BatchNorm's batch statistics now come from that many")


def _validator(config, device):
    from .data import PairDataset
    from .data.loader import make_loader
    from .validation import Validator

    val = config.train.val
    if val.data is None and val.manifest is None:
        return None
    loader = None
    if val.data is not None:
        try:
            held_out = PairDataset.from_config(Path(val.data), config.data, seed=config.train.seed)
        except SchemaError:
            if os.path.lexists(val.data):
                raise
            # the reader's hint (finish `labelgen run`) misleads when the folder was never made
            raise ConfigError("train.val.data: no such folder", path=val.data, kind="missing_val_data",
                              hint="give the folder a `labelgen run --out DIR` over held-out scenes wrote: --set "
                                   "train.val.data=DIR; or --set train.val.data=null to validate without it") from None
        loader = make_loader(held_out, min(config.train.batch_size, len(held_out)), 0, config.train.seed,
                             shuffle=False)
    pose = None
    if val.manifest is not None:
        from ..eval.pose_validation import PoseValidation

        pose = PoseValidation(val)
    return Validator(config, device, loader, pose)


def run_train(args) -> int:
    from .distributed import placement_from
    from .stopping import TrainingStopped, stop_requests

    if args.data is None or args.run_dir is None:
        raise ConfigError("--data and --run-dir are required to train", hint="see labelgen train --help")
    placement = placement_from()
    with stop_requests() as stop:
        try:
            return _train(args, stop, placement)
        except TrainingStopped as stopped:
            if placement.is_main:
                print(f"labelgen train: {stopped.line()}", file=sys.stderr, flush=True)
            return stopped.exit_code
        except LabelgenError as err:
            if placement.is_main:
                raise
            if _speaks(err, placement):
                print(f"labelgen train: error: rank {placement.rank}: {err}", file=sys.stderr, flush=True)
            return 2


def _speaks(err, placement) -> bool:
    """Whether rank > 0 prints its error: not one every rank raises alike (rank 0 says it), and a lost rank
    only from the lowest rank still there (rank 0 being gone)."""
    from .distributed import RankLost

    if getattr(err, "every_rank", False) or err.kind == "non_finite_loss":
        return False
    if isinstance(err, RankLost):
        gone = {0} if err.lost is None else set(err.lost)  # None: the store's host, rank 0 under srun
        return 0 in gone and placement.rank == min(set(range(placement.size)) - gone)
    return True


def _train(args, stop, placement) -> int:
    from .distributed import check_sync_bn, join, raise_if_rank_lost
    from .loop import seed_everything
    from .train_recipe import micro_batch

    try:
        config = _config(args)
        micro_batch(config.train, placement.size)
        seed_everything(config.train.seed)  # before the model is built: its initial weights come from the seed
        device = _device(args.device, placement)
        check_sync_bn(config, device)
    except LabelgenError as err:
        err.every_rank = True  # the same on every rank: rank 0 alone says it
        raise
    world = join(placement, device)
    try:
        return _train_joined(args, stop, config, device, world)
    except RuntimeError as err:  # a collective outside the steps (DDP's start, the run directory's check)
        raise_if_rank_lost(world, err, "start-up", None)
        raise
    finally:
        world.close()


def _train_joined(args, stop, config, device, world) -> int:
    from ..errors import InputError
    from .data import PairDataset
    from .loop import epoch_batches, run_files, train
    from .model import GESS

    # what can refuse the start is read before RUN_DIR is created and locked: a refused start leaves nothing
    dataset = PairDataset.from_config(args.data, config.data, seed=config.train.seed)
    if len(dataset) < config.train.batch_size:
        raise InputError(f"{len(dataset)} pair(s) < batch size {config.train.batch_size}: no full batch",
                         path=args.data, kind="empty_dataset",
                         hint=f"--set train.batch_size={max(len(dataset), 1)} or fewer, or add pairs")
    validator = _validator(config, device) if world.is_main else None
    with _run_dir_on_rank0(args, world):
        if dataset.has_semantic_labels is False and world.is_main:
            print(f"labelgen train: warning: no sample of {dataset.describe()} has semantic labels (no "
                  "segmentation input): L_seg has nothing to learn from; normals, stability and the rest are "
                  "still supervised", file=sys.stderr)
        source, per_epoch = epoch_batches(dataset, config.train.batch_size, num_workers=config.train.num_workers,
                                          seed=config.train.seed, pin_memory=device.type == "cuda",
                                          rank=world.rank, world=world.size)
        if world.is_main:
            note = _resumed_note(args.run_dir, config, world.size) if args.resume else ""
            print(_describe_start(config, config.train.steps, device, world.size, note), file=sys.stderr)
        log = train(GESS(config.model), source, config, args.run_dir, device=device, steps_per_epoch=per_epoch,
                    resume=args.resume, progress=not args.no_progress,
                    validator=validator, stop=stop, world=world,
                    data=args.data)
    if not world.is_main:
        return 0
    last = log.last or {}
    losses = ", ".join(f"{k} {v:.4g}" for k, v in last.items() if k not in ("step", "epoch", "lr", "grad_norm"))
    ranks = f" x {world.size} ranks" if world.size > 1 else ""
    print(f"labelgen train: {last.get('step', 0)} steps on {device}{ranks}; last step: {losses}")
    for what, path in run_files(args.run_dir).items():
        print(f"  {what + ':':18} {path}")
    if (args.run_dir / "tb").is_dir():
        print(f"  watch it with: tensorboard --logdir {args.run_dir / 'tb'}")
    return 0


@contextlib.contextmanager
def _run_dir_on_rank0(args, world):
    """Rank 0 holds RUN_DIR's lock for the whole run and checks it may start there; the other ranks learn
    whether it did (and stop quietly when not: rank 0 says why)."""
    from .files import locked_run_dir
    from .loop import checkpoint_path

    with contextlib.ExitStack() as stack:
        refused = None
        if world.is_main:
            try:
                stack.enter_context(locked_run_dir(args.run_dir))
                if not args.resume and checkpoint_path(args.run_dir).exists():
                    raise ConfigError("the run directory already holds a checkpoint", path=args.run_dir,
                                      hint="pass --resume to continue it, or choose a new --run-dir")
            except LabelgenError as err:
                refused = err
        if world.max(int(refused is not None)) and refused is None:
            error = LabelgenError("rank 0 refused to start (its line says why)", kind="refused_by_rank0")
            error.every_rank = True
            raise error
        if refused is not None:
            raise refused
        yield


def run_plot(args) -> int:
    from .log import plot_run

    print(f"wrote {plot_run(args.plot_run)}")
    return 0


def run_export(args) -> int:
    from ..eval.export_features import export_features
    from ..eval.feature_writer import export_matches, read_pair_list
    from ..eval.matching import Matcher

    if args.top_k < 1 or args.nms < 0 or args.batch_size < 1 or (args.resize is not None and args.resize < 8):
        raise ConfigError("--top-k and --batch-size must be >= 1, --nms >= 0, --resize >= 8")
    if (args.pairs is None) != (args.matches is None):
        raise ConfigError("--pairs and --matches go together: the pair list to match and the matches.h5 to write")
    matcher = Matcher(args.matcher) if args.pairs is not None else None
    pairs = read_pair_list(args.pairs) if args.pairs is not None else None  # a bad list fails before extraction
    summary = export_features(args.checkpoint or args.extractor, args.images, args.out, top_k=args.top_k,
                              nms=args.nms, long_side=args.resize, batch_size=args.batch_size,
                              device=_device(args.device), progress=not args.no_progress, layout=args.layout,
                              root=args.root)
    report = {"out": str(args.out), "written": summary["written"], "skipped": len(summary["skipped"])}
    if pairs is not None and summary["written"]:
        matched = export_matches(args.out, pairs, args.matches, matcher)
        report.update(matches=str(args.matches), pairs_written=matched["written"],
                      pairs_skipped=len(matched["skipped"]))
        if matched["skipped"]:
            name0, name1 = matched["skipped"][0]
            print(f"labelgen export-features: {len(matched['skipped'])} pair(s) name an image without features, "
                  f"the first: {name0} {name1}", file=sys.stderr)
    print(json.dumps(report))
    return 0 if summary["written"] else 2


def run_export_model(args) -> int:
    from .export_model import export_model

    metadata = export_model(args.checkpoint, args.model_format, args.out, size=args.size, top_k=args.top_k,
                            nms=args.nms)
    print(json.dumps({"out": str(args.out), **{key: metadata[key] for key in ("format", "opset", "image_size",
                                                                            "top_k", "nms", "descriptor_dim")}}))
    return 0
