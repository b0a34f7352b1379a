"""`labelgen eval PROTOCOL`: one subcommand per protocol class of PROTOCOLS (its own options, then the shared
extractor, matcher and estimator options)."""
from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from .estimators import ESTIMATORS
from .extractor_specs import DEFAULT_MAX_KEYPOINTS, SPEC_HELP, ExtractorSpec
from .homography import HomographyProtocol
from .localization import LocalizationProtocol
from .matching import MATCHER_HELP
from .pose import PoseProtocol
from .reconstruction import ReconstructionProtocol

PROTOCOLS = (PoseProtocol, HomographyProtocol, ReconstructionProtocol, LocalizationProtocol)


def _common(parser, estimators: tuple) -> None:
    parser.add_argument("--extractor", required=True, nargs="+", action="extend", metavar="SPEC",
                        help=f"{SPEC_HELP}; several give one table (repeatable)")
    _shared(parser, estimators)
    parser.add_argument("--export-features", choices=("labelgen", "hloc"), metavar="LAYOUT",
                        help="also write each extractor's features of the evaluated images and their matches to "
                             "OUT/features/ in labelgen's or hloc's layout (features.h5 + matches.h5)")
    parser.add_argument("--out", required=True, type=Path,
                        help="output folder (results, plots, feature cache); one eval at a time")


def _shared(parser, estimators: tuple = ESTIMATORS) -> None:
    """The matcher, estimator and GESS options of every protocol and of `eval watch`."""
    parser.add_argument("--matcher", default="mnn", metavar="MATCHER", help=f"{MATCHER_HELP} (default mnn)")
    if estimators == ESTIMATORS:
        parser.add_argument("--estimator", default="opencv", choices=ESTIMATORS,
                            help="RANSAC of OpenCV (default) or PoseLib's LO-RANSAC (the eval extra)")
    else:  # the protocol runs its own estimation (COLMAP's)
        parser.set_defaults(estimator=estimators[0])
    parser.add_argument("--max-keypoints", type=int, metavar="N",
                        help="keypoints per image, for every extractor (precomputed: the best by score); default: "
                             f"the protocol's ({DEFAULT_MAX_KEYPOINTS} for pose, homography and reconstruction, "
                             "10000 for localization, the paper's Aachen cap)")
    parser.add_argument("--nms", type=int, default=4,
                        help="GESS non-maximum suppression radius, px (default 4)")
    parser.add_argument("--device", default="auto", help="GESS inference device: auto, cpu or cuda[:N]")
    parser.add_argument("--batch-size", type=int, default=8, help="same-size images per GESS forward pass")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def register(subparsers) -> None:
    import argparse

    evaluate = subparsers.add_parser("eval", help="evaluate local features: relative pose, HPatches, "
                                                           "reconstruction, localization",
                                     description="Evaluate GESS checkpoints, OpenCV baselines or precomputed "
                                                 "features with the paper's protocols.")
    kinds = evaluate.add_subparsers(dest="eval_kind", required=True)
    for protocol in PROTOCOLS:
        parser = kinds.add_parser(protocol.name, help=protocol.summary, description=protocol.description,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
        protocol.add_arguments(parser)
        _common(parser, protocol.estimators)
        parser.set_defaults(func=run_protocol, protocol=protocol)
    from .watch import WATCH_HELP

    watch = kinds.add_parser("watch", help="evaluate a training run's checkpoints as they appear",
                             description=WATCH_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    watch.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the --run-dir of labelgen train")
    watch.add_argument("--pose", type=Path, metavar="MANIFEST", help="relative pose on this manifest's pairs")
    watch.add_argument("--root", type=Path, help="data root of the --pose manifest (default: its folder)")
    watch.add_argument("--pairs", type=Path, help="pose pairs (default: MANIFEST.pairs.jsonl)")
    watch.add_argument("--resize", type=int, metavar="LONG_SIDE", help="pose: scale images down to this long side")
    watch.add_argument("--homography", type=Path, metavar="ROOT", help="HPatches on this hpatches-sequences-release")
    watch.add_argument("--best", help="metric best.pt is chosen by, higher is better (default pose/auc@10, or "
                                      "homography/auc@3 without --pose)")
    watch.add_argument("--once", action="store_true", help="evaluate what is there now, then exit")
    watch.add_argument("--poll", type=float, default=30.0, metavar="SECONDS", help="look for checkpoints this often")
    _shared(watch)
    watch.set_defaults(func=run_watch)


def _check_watch_settings(args) -> None:
    """eval watch builds its GESS extractors itself, without an ExtractorSpec's checks."""
    if (args.max_keypoints is not None and args.max_keypoints < 1) or args.batch_size < 1 or args.nms < 0:
        raise ConfigError("--max-keypoints and --batch-size must be >= 1, --nms >= 0")


def max_keypoints_of(args, protocol) -> int:
    """--max-keypoints, else the protocol's default."""
    return protocol.default_max_keypoints if args.max_keypoints is None else args.max_keypoints


def _extractors(args, long_side: int | None, max_keypoints: int | None = None) -> list:
    """Every --extractor built before any work starts, so a missing checkpoint fails at once; each is capped at
    `max_keypoints` (default: --max-keypoints, else 2048), precomputed features included."""
    from .extractors import build_extractor

    if max_keypoints is None:
        max_keypoints = DEFAULT_MAX_KEYPOINTS if args.max_keypoints is None else args.max_keypoints
    specs = [ExtractorSpec(text, max_keypoints=max_keypoints, long_side=long_side, nms=args.nms,
                           device=args.device, batch_size=args.batch_size) for text in dict.fromkeys(args.extractor)]
    return [build_extractor(spec) for spec in specs]


def run_protocol(args) -> int:
    protocol = args.protocol.from_args(args)
    max_keypoints = max_keypoints_of(args, protocol)
    extractors = _extractors(args, protocol.resize, max_keypoints)
    return protocol.run(extractors, args.out, {"max_keypoints": max_keypoints},
                        export_layout=args.export_features)


def run_watch(args) -> int:
    from ..device import resolve_device
    from .watch import watch

    _check_watch_settings(args)
    common = {"estimator": args.estimator, "matcher": args.matcher, "progress": not args.no_progress}
    protocols = []
    if args.pose is not None:
        protocols.append(PoseProtocol(args.pose, args.root or args.pose.parent, args.pairs, args.resize, **common))
    if args.homography is not None:
        protocols.append(HomographyProtocol(args.homography, **common))
    if not protocols:
        raise ConfigError("eval watch needs --pose MANIFEST and/or --homography ROOT")
    options = {"max_keypoints": max_keypoints_of(args, protocols[0]), "nms": args.nms,
               "device": resolve_device(args.device), "batch_size": args.batch_size}
    best = args.best or ("pose/auc@10" if args.pose is not None else "homography/auc@3")
    return watch(args.run_dir, protocols, best=best, extractor_options=options, once=args.once, poll_s=args.poll)
