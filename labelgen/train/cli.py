"""`labelgen train`, `labelgen export-features` and `labelgen export-model`."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import ConfigError


def _device(name: str):
    import torch

    from ..device import resolve_device

    return torch.device(resolve_device(name))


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
                                   description="Run a trained GESS checkpoint on images; write features to HDF5.")
    export.add_argument("--checkpoint", required=True, type=Path)
    export.add_argument("--images", required=True, type=Path, help="image folder, or a text file of image paths")
    export.add_argument("--out", required=True, type=Path, help="output .h5")
    export.add_argument("--top-k", type=int, default=2048, help="keypoints per image (default 2048)")
    export.add_argument("--nms", type=int, default=4, help="non-maximum suppression radius in px (default 4)")
    export.add_argument("--resize", type=int, metavar="LONG_SIDE",
                        help="scale images down to this long side first (default: stored size)")
    export.add_argument("--batch-size", type=int, default=1, help="same-size images per forward pass (default 1)")
    export.add_argument("--device", default="auto")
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


def _describe_start(config, total_steps, device) -> str:
    b, crop = config.train.batch_size, config.data.crop
    length = f"{total_steps} steps" if total_steps else f"{config.train.epochs} epoch(s)"
    small = " (CPU-sized: --set data.crop=256 --set train.batch_size=2)" if device.type == "cpu" else ""
    return f"labelgen train: {length} of {b} pairs ({2 * b} crops of {crop} x {crop} px) on {device}{small}"


def _validator(config, device):
    from .data import PairDataset
    from .data.loader import make_loader
    from .validation import Validator

    val = config.train.val
    if val.data is None and val.manifest is None:
        return None
    loader = None
    if val.data is not None:
        held_out = PairDataset.from_config(Path(val.data), config.data, seed=config.train.seed)
        loader = make_loader(held_out, min(config.train.batch_size, len(held_out)), 0, config.train.seed,
                             shuffle=False)
    return Validator(config, device, loader)


def run_train(args) -> int:
    from .stopping import TrainingStopped, stop_requests

    if args.data is None or args.run_dir is None:
        raise ConfigError("--data and --run-dir are required to train", hint="see labelgen train --help")
    with stop_requests() as stop:
        try:
            return _train(args, stop)
        except TrainingStopped as stopped:
            print(f"labelgen train: {stopped.line()}", file=sys.stderr, flush=True)
            return stopped.exit_code


def _train(args, stop) -> int:
    from ..errors import InputError
    from .data import PairDataset
    from .files import locked_run_dir
    from .loop import checkpoint_path, epoch_batches, run_files, seed_everything, train
    from .model import GESS

    config = _config(args)
    seed_everything(config.train.seed)  # before the model is built: its initial weights come from the seed
    device = _device(args.device)
    with locked_run_dir(args.run_dir):
        if not args.resume and checkpoint_path(args.run_dir).exists():
            raise ConfigError("the run directory already holds a checkpoint", path=args.run_dir,
                              hint="pass --resume to continue it, or choose a new --run-dir")
        dataset = PairDataset.from_config(args.data, config.data, seed=config.train.seed)
        if len(dataset) < config.train.batch_size:
            raise InputError(f"{len(dataset)} pair(s) < batch size {config.train.batch_size}: no full batch",
                             path=args.data, kind="empty_dataset",
                             hint=f"--set train.batch_size={max(len(dataset), 1)} or fewer, or add pairs")
        if dataset.has_semantic_labels is False:
            print(f"labelgen train: warning: no sample of {dataset.describe()} has semantic labels (no "
                  "segmentation input): L_seg has nothing to learn from; normals, stability and the rest are "
                  "still supervised", file=sys.stderr)
        source, per_epoch = epoch_batches(dataset, config.train.batch_size, num_workers=config.train.num_workers,
                                          seed=config.train.seed, pin_memory=device.type == "cuda")
        print(_describe_start(config, config.train.steps, device), file=sys.stderr)
        log = train(GESS(config.model), source, config, args.run_dir, device=device, steps_per_epoch=per_epoch,
                    resume=args.resume, progress=not args.no_progress, validator=_validator(config, device),
                    stop=stop)
    last = log.last or {}
    losses = ", ".join(f"{k} {v:.4g}" for k, v in last.items() if k not in ("step", "epoch", "lr", "grad_norm"))
    print(f"labelgen train: {last.get('step', 0)} steps on {device}; last step: {losses}")
    for what, path in run_files(args.run_dir).items():
        print(f"  {what + ':':18} {path}")
    if (args.run_dir / "tb").is_dir():
        print(f"  watch it with: tensorboard --logdir {args.run_dir / 'tb'}")
    return 0


def run_plot(args) -> int:
    from .log import plot_run

    print(f"wrote {plot_run(args.plot_run)}")
    return 0


def run_export(args) -> int:
    from .export import export_features

    if args.top_k < 1 or args.nms < 0 or args.batch_size < 1 or (args.resize is not None and args.resize < 8):
        raise ConfigError("--top-k and --batch-size must be >= 1, --nms >= 0, --resize >= 8")
    summary = export_features(args.checkpoint, args.images, args.out, top_k=args.top_k, nms=args.nms,
                              long_side=args.resize, batch_size=args.batch_size,
                              device=_device(args.device), progress=not args.no_progress)
    print(json.dumps({"out": str(args.out), "written": summary["written"], "skipped": len(summary["skipped"])}))
    return 0 if summary["written"] else 2


def run_export_model(args) -> int:
    from .export_model import export_model

    metadata = export_model(args.checkpoint, args.model_format, args.out, size=args.size, top_k=args.top_k,
                            nms=args.nms)
    print(json.dumps({"out": str(args.out), **{key: metadata[key] for key in ("format", "opset", "image_size",
                                                                            "top_k", "nms", "descriptor_dim")}}))
    return 0
