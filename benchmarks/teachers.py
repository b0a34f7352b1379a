"""Each teacher stage inside `labelgen run` against the bare model call on the same batches, same process.

Run: python benchmarks/teachers.py [--arch moge-vits m2f-swin-t] [--size 240 320] [--images 4] [--batch 2 [4 ...]]
     [--tokens 600] [--homographies 8] [--device cpu] [--m2f-head random|confident]
Real-size architectures with random weights (the FLOPs of the trained ones): MoGe-2 ViT-S / ViT-L
(moge-vits, moge-vitl) and Mask2Former Swin-T / Swin-L with 200 queries over COCO's 133 classes (m2f-swin-t,
m2f-swin-l), saved as checkpoints and loaded through labelgen's checkpoint path. For each architecture:
  - bare: the model call alone (MoGe infer() / Mask2Former forward) on device-resident same-size batches,
    timed before and after the run (the two bound the machine's drift during it);
  - run: `labelgen run` (threads scheduler, one worker, a fresh teacher cache) over a demo scene of the
    same images with only that teacher on: decode, batching, transfer, post-processing, labels (keypoints
    with --homographies), shard writing around the same forwards, which take one image at a time (the
    built-in teachers are not batch-invariant, teachers/stage.py): the bare batch of B against the run at
    batch B is what that costs, the bare batch 1 against batch B (--batch 1 B) the same without the run;
and prints s/image of both, the stage's own time (report timings.teacher_s), the model calls' time inside the
run (timed around the same call), the overhead (run - forward in the run) / forward in the run (the machine's
drift cancels: the goal's measure) and (run - bare) / bare against the mean bare and, on CUDA, the peak GPU memory per batch (torch.cuda.max_memory_allocated
of each bare batch, and the run report's teachers.<role>.peak_gpu_mib). For Mask2Former it also times the panoptic
post-processing alone on the same outputs: labelgen's (teachers/panoptic.py) and transformers'. --m2f-head
confident makes every query claim a class (random weights keep none above the 0.8 threshold): the
post-processing's worst case, all 200 queries kept. Goal: overhead at most 10 % of the forward.
MegaDepth sizes on CUDA: --size 768 1024 --tokens 1200 --images 32 --batch 4 (benchmarks/device_teachers.sh).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from labelgen.demo.dataset import SCENE_INFO_DIR, make_demo_dataset
from labelgen.engine.run import run
from labelgen.engine.run_recipe import load_run_config
from labelgen.io.images import read_image_file
from labelgen.io.megadepth import index_megadepth
from labelgen.teachers.device import autocast, peak_memory
from labelgen.teachers.panoptic import panoptic_segments
from labelgen.teachers.registry import loaded_teacher, resolve_teacher
from labelgen.teachers.teacher_section import NormalsTeacherConfig, SegmentationTeacherConfig

# DINOv2 backbones from MoGe's own table; neck and heads follow MoGe-2's layout (5 levels, conv-transpose
# upsampling), the backbone holding almost all of the FLOPs
MOGE_ARCHS = {"moge-vits": ("dinov2_vits14", [384, 192, 96, 64, 32]),
              "moge-vitl": ("dinov2_vitl14", [1024, 512, 256, 128, 64])}
SWIN_ARCHS = {"m2f-swin-t": (96, [2, 2, 6, 2], [3, 6, 12, 24], 7), "m2f-swin-l": (192, [2, 2, 18, 2], [6, 12, 24, 48], 12)}


def moge_checkpoint(arch: str, folder: Path) -> Path:
    from moge.model.v2 import MoGeModel

    backbone, widths = MOGE_ARCHS[arch]
    dim = widths[0]
    head = {"dim_in": widths, "dim_res_blocks": widths, "resamplers": ["conv_transpose"] * 4, "num_res_blocks": 2}
    config = {"encoder": {"backbone": backbone, "intermediate_layers": 4, "dim_out": dim},
              "neck": {**head, "dim_in": [dim + 2, 2, 2, 2, 2], "dim_out": [None] * 5},
              "points_head": {**head, "dim_out": [None] * 4 + [3]}, "normal_head": {**head, "dim_out": [None] * 4 + [3]},
              "mask_head": {**head, "dim_out": [None] * 4 + [1]}, "scale_head": {"dims": [dim, dim, 1]},
              "remap_output": "exp", "num_tokens_range": [1200, 3600]}
    path = folder / f"{arch}.pt"
    torch.save({"model_config": config, "model": MoGeModel(**config).state_dict()}, path)
    return path


def mask2former_checkpoint(arch: str, folder: Path, hw: tuple[int, int], confident: bool = False) -> Path:
    from transformers import Mask2FormerConfig, Mask2FormerForUniversalSegmentation, SwinConfig
    from transformers.models.mask2former.image_processing_pil_mask2former import Mask2FormerImageProcessorPil

    embed, depths, heads, window = SWIN_ARCHS[arch]
    swin = SwinConfig(embed_dim=embed, depths=depths, num_heads=heads, window_size=window,
                      out_features=["stage1", "stage2", "stage3", "stage4"])
    names = {k: f"class{k}" for k in range(133)}
    config = Mask2FormerConfig(backbone_config=swin, num_queries=200, use_pretrained_backbone=False, id2label=names,
                               label2id={v: k for k, v in names.items()})
    path = folder / (arch + ("-confident" if confident else ""))
    model = Mask2FormerForUniversalSegmentation(config)
    if confident:  # as tests/teachers/tiny.py: each query's top class far above the others and "no object"
        with torch.no_grad():
            model.class_predictor.weight.mul_(40.0)
            model.class_predictor.bias[-1] = -40.0
    model.save_pretrained(path)
    # inputs at the images' own size (COCO panoptic checkpoints resize to a shortest edge of 800)
    Mask2FormerImageProcessorPil(size={"shortest_edge": min(hw), "longest_edge": max(hw)}).save_pretrained(path)
    return path


def bare_seconds(teacher, images: np.ndarray, batch: int, device: str, tokens: int) -> tuple[float, list]:
    """(seconds of the model calls alone over `images` in batches, inputs already on the device (one warm-up),
    the peak GPU MiB of each batch (None on the CPU))."""
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    if hasattr(teacher, "infer"):    # MoGe-2
        fp16 = device.startswith("cuda")
        batches = [torch.from_numpy(images[k:k + batch]).to(device).permute(0, 3, 1, 2).float() / 255
                   for k in range(0, len(images), batch)]
        call = lambda x: teacher.model.infer(x, num_tokens=tokens, use_fp16=fp16)
    else:                             # Mask2Former
        batches = [mask2former_inputs(teacher, images[k:k + batch]) for k in range(0, len(images), batch)]

        def call(inputs):
            with torch.inference_mode(), autocast(device, teacher.cfg.precision):
                return teacher.model(**inputs)
    call(batches[0])
    sync()
    seconds, peaks = 0.0, []
    for x in batches:
        with peak_memory(device) as peak:
            start = time.perf_counter()
            call(x)
            sync()
            seconds += time.perf_counter() - start
        peaks.append(peak["mib"])
    return seconds, peaks


class TimedCalls:
    """Wraps the teacher's model call (MoGe infer / Mask2Former forward) for the run, adding up its seconds:
    the forward inside the run, measured on the run's own batches (the machine's drift cancels)."""

    def __init__(self, teacher, device: str):
        self.module, self.name = teacher.model, "infer" if hasattr(teacher, "infer") else "forward"
        self.original, self.seconds = getattr(self.module, self.name), 0.0
        self.sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)

    def __call__(self, *args, **kwargs):
        self.sync()
        start = time.perf_counter()
        result = self.original(*args, **kwargs)
        self.sync()
        self.seconds += time.perf_counter() - start
        return result

    def __enter__(self):
        setattr(self.module, self.name, self)
        return self

    def __exit__(self, *exc):
        delattr(self.module, self.name)


def mask2former_inputs(teacher, images: np.ndarray) -> dict:
    return {k: v.to(teacher.device) for k, v in teacher.processor(images=list(images), return_tensors="pt").items()}


def post_processing_seconds(teacher, images: np.ndarray, batch: int, device: str) -> tuple[float, float, int]:
    """(labelgen's, transformers' panoptic post-processing seconds over the batches' outputs, segments found)."""
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    totals, segments = [0.0, 0.0], 0
    for k in range(0, len(images), batch):
        with torch.inference_mode(), autocast(device, teacher.cfg.precision):
            outputs = teacher.model(**mask2former_inputs(teacher, images[k:k + batch]))
        outputs.class_queries_logits = outputs.class_queries_logits.float()
        outputs.masks_queries_logits = outputs.masks_queries_logits.float()
        hw, settings = images.shape[1:3], teacher.settings
        sync()
        start = time.perf_counter()
        ours = panoptic_segments(outputs.class_queries_logits, outputs.masks_queries_logits, hw, settings)
        sync()
        middle = time.perf_counter()
        theirs = teacher.processor.post_process_panoptic_segmentation(
            outputs, threshold=settings.threshold, mask_threshold=settings.mask_threshold,
            overlap_mask_area_threshold=settings.overlap_mask_area_threshold, label_ids_to_fuse=set(),
            target_sizes=[hw] * len(outputs.class_queries_logits))
        [result["segmentation"].cpu() for result in theirs]
        totals[0] += middle - start
        totals[1] += time.perf_counter() - middle
        segments += sum(len(result.segments) for result in ours)
    return totals[0], totals[1], segments


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--arch", nargs="+", default=["moge-vits", "m2f-swin-t"],
                        choices=[*MOGE_ARCHS, *SWIN_ARCHS])
    parser.add_argument("--size", nargs=2, type=int, default=[240, 320], metavar=("H", "W"))
    parser.add_argument("--images", type=int, default=4)
    parser.add_argument("--batch", type=int, nargs="+", default=[2], help="one or more batch sizes")
    parser.add_argument("--tokens", type=int, default=600)
    parser.add_argument("--homographies", type=int, default=8)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--m2f-head", choices=["random", "confident"], default="random")
    args = parser.parse_args()
    warnings.filterwarnings("ignore", "In CPU autocast", UserWarning)  # MoGe's fp32 autocast, declined on the CPU
    torch.set_num_threads(1)  # as in a shard task (labelgen.engine.stages.pack: one thread per task)
    work = Path(tempfile.mkdtemp(prefix="labelgen-teachers-bench-"))
    data = work / "data"
    make_demo_dataset(data, n_scenes=1, n_images=args.images, size=tuple(args.size))
    indexed = index_megadepth(data, scene_info=SCENE_INFO_DIR, trust_pickle=True)
    indexed.write(data / "manifest.jsonl")
    images = np.stack([read_image_file(data / r.image)[0] for r in indexed.records])
    print(f"{args.images} images {args.size[1]}x{args.size[0]}, device {args.device}, one torch thread, "
          f"Mask2Former head {args.m2f_head}")
    for arch in args.arch:
        checkpoint = (moge_checkpoint(arch, work) if arch in MOGE_ARCHS else
                      mask2former_checkpoint(arch, work, tuple(args.size), args.m2f_head == "confident"))
        for batch in args.batch:
            measure(arch, checkpoint, batch, images, data, work, args)
    sys.stdout.flush()


def measure(arch: str, checkpoint: Path, batch: int, images: np.ndarray, data: Path, work: Path, args) -> None:
    """One architecture at one batch size: bare, the run, post-processing; prints its lines."""
    moge = arch in MOGE_ARCHS
    role = "normals" if moge else "segmentation"
    section = {"model": "moge" if moge else "mask2former", "checkpoint": str(checkpoint), "batch_size": batch}
    if moge:
        section["num_tokens"] = args.tokens
    cfg = (NormalsTeacherConfig if moge else SegmentationTeacherConfig)(**section)
    teacher = loaded_teacher(resolve_teacher(role, cfg, allow_download=False), args.device)  # kept for the run
    before, peaks = bare_seconds(teacher, images, batch, args.device, args.tokens)
    overrides = [f"input.manifest={data / 'manifest.jsonl'}", f"input.root={data}", "input.kind=manifest",
                 "engine.scheduler=threads", "engine.workers=1", f"engine.device={args.device}",
                 f"engine.batch_size={batch}", f"output.shard_size={args.images}",
                 f"keypoints.num_homographies={args.homographies}", f"teachers.cache={work / f'cache-{arch}-{batch}'}",
                 *[f"teachers.{role}.{key}={value}" for key, value in section.items()]]
    with TimedCalls(teacher, args.device) as forward:
        report = run(load_run_config(None, overrides), work / f"out-{arch}-{batch}", progress=False).report
    after, _ = bare_seconds(teacher, images, batch, args.device, args.tokens)
    assert report["teachers"][role]["computed"] == args.images, json.dumps(report["teachers"])
    bare, labelling, timings, n = (before + after) / 2, report["timings"]["labelling_s"], report["timings"], args.images
    print(f"{arch:11s} batch {batch}: bare {before / n:7.3f} / {after / n:.3f} s/image (before / after the run) | run "
          f"{labelling / n:7.3f} s/image (teacher stage {timings['teacher_s'] / n:.3f}, labels "
          f"{timings['label_s'] / n:.3f}, write {timings['write_s'] / n:.3f}; forward "
          f"{forward.seconds / n:.3f}) | overhead {100 * (labelling - forward.seconds) / forward.seconds:+.1f} % of "
          f"the run's forward, {100 * (labelling - bare) / bare:+.1f} % of the mean bare")
    if args.device.startswith("cuda"):
        print(f"{'':11s} peak GPU MiB per bare batch of {batch}: {', '.join(f'{p:.0f}' for p in peaks)}; "
              f"in the run: {report['teachers'][role].get('peak_gpu_mib', 0):.0f}")
    if not moge:
        ours, theirs, found = post_processing_seconds(teacher, images, batch, args.device)
        print(f"{'':11s} panoptic post-processing {ours / n:.4f} s/image (labelgen) against {theirs / n:.4f} "
              f"(transformers), {found} segments")


if __name__ == "__main__":
    main()
