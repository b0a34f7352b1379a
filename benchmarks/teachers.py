"""Each teacher stage inside `labelgen run` against the bare model call on the same batches, same process.

Run: python benchmarks/teachers.py [--arch moge-vits m2f-swin-t] [--size 240 320] [--images 4] [--batch 2]
     [--tokens 600] [--homographies 8] [--device cpu]
Real-size architectures with random weights (the FLOPs of the trained ones): MoGe-2 ViT-S / ViT-L
(moge-vits, moge-vitl) and Mask2Former Swin-T / Swin-L with 200 queries over COCO's 133 classes (m2f-swin-t,
m2f-swin-l), saved as checkpoints and loaded through labelgen's checkpoint path. For each architecture:
  - bare: the model call alone (MoGe infer() / Mask2Former forward) on device-resident same-size batches;
  - run: `labelgen run` (threads scheduler, one worker, a fresh teacher cache) over a demo scene of the
    same images with only that teacher on: decode, batching, transfer, post-processing, labels (keypoints
    with --homographies), shard writing around the same forwards;
and prints s/image of both, the stage's own time (report timings.teacher_s), the overhead
(run - bare) / bare and, on CUDA, the peak GPU memory of the bare calls at that batch size. Goal: at most 10 % on the GPU, where the forward dominates.
MegaDepth sizes on CUDA: --size 768 1024 --tokens 1200 --images 32 --batch 4 --arch moge-vitl m2f-swin-l.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from labelgen.demo.dataset import SCENE_INFO_DIR, make_demo_dataset
from labelgen.engine.run import run
from labelgen.engine.run_recipe import load_run_config
from labelgen.io.images import read_image_file
from labelgen.io.megadepth import index_megadepth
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


def mask2former_checkpoint(arch: str, folder: Path, hw: tuple[int, int]) -> Path:
    from transformers import Mask2FormerConfig, Mask2FormerForUniversalSegmentation, SwinConfig
    from transformers.models.mask2former.image_processing_pil_mask2former import Mask2FormerImageProcessorPil

    embed, depths, heads, window = SWIN_ARCHS[arch]
    swin = SwinConfig(embed_dim=embed, depths=depths, num_heads=heads, window_size=window,
                      out_features=["stage1", "stage2", "stage3", "stage4"])
    names = {k: f"class{k}" for k in range(133)}
    config = Mask2FormerConfig(backbone_config=swin, num_queries=200, use_pretrained_backbone=False, id2label=names,
                               label2id={v: k for k, v in names.items()})
    path = folder / arch
    Mask2FormerForUniversalSegmentation(config).save_pretrained(path)
    # inputs at the images' own size (COCO panoptic checkpoints resize to a shortest edge of 800)
    Mask2FormerImageProcessorPil(size={"shortest_edge": min(hw), "longest_edge": max(hw)}).save_pretrained(path)
    return path


def bare_seconds(teacher, images: np.ndarray, batch: int, device: str, tokens: int) -> float:
    """Seconds of the model calls alone over `images` in batches, inputs already on the device (one warm-up)."""
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    if hasattr(teacher, "infer"):    # MoGe-2
        fp16 = device.startswith("cuda")
        batches = [torch.from_numpy(images[k:k + batch]).to(device).permute(0, 3, 1, 2).float() / 255
                   for k in range(0, len(images), batch)]
        call = lambda x: teacher.model.infer(x, num_tokens=tokens, use_fp16=fp16)
    else:                             # Mask2Former
        batches = [teacher.processor(images=list(images[k:k + batch]), return_tensors="pt").to(device)
                   for k in range(0, len(images), batch)]
        autocast = torch.autocast("cuda", dtype=torch.float16, enabled=device.startswith("cuda"))

        def call(inputs):
            with torch.inference_mode(), autocast:
                return teacher.model(**inputs)
    call(batches[0])
    sync()
    start = time.perf_counter()
    for x in batches:
        call(x)
    sync()
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--arch", nargs="+", default=["moge-vits", "m2f-swin-t"],
                        choices=[*MOGE_ARCHS, *SWIN_ARCHS])
    parser.add_argument("--size", nargs=2, type=int, default=[240, 320], metavar=("H", "W"))
    parser.add_argument("--images", type=int, default=4)
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--tokens", type=int, default=600)
    parser.add_argument("--homographies", type=int, default=8)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as in a shard task (labelgen.engine.stages.pack: one thread per task)
    work = Path(tempfile.mkdtemp(prefix="labelgen-teachers-bench-"))
    data = work / "data"
    make_demo_dataset(data, n_scenes=1, n_images=args.images, size=tuple(args.size))
    indexed = index_megadepth(data, scene_info=SCENE_INFO_DIR, trust_pickle=True)
    indexed.write(data / "manifest.jsonl")
    images = np.stack([read_image_file(data / r.image)[0] for r in indexed.records])
    print(f"{args.images} images {args.size[1]}x{args.size[0]}, batch {args.batch}, device {args.device}, "
          "one torch thread")
    for arch in args.arch:
        moge = arch in MOGE_ARCHS
        role = "normals" if moge else "segmentation"
        checkpoint = moge_checkpoint(arch, work) if moge else mask2former_checkpoint(arch, work, tuple(args.size))
        section = {"model": "moge" if moge else "mask2former", "checkpoint": str(checkpoint), "batch_size": args.batch}
        if moge:
            section["num_tokens"] = args.tokens
        cfg = (NormalsTeacherConfig if moge else SegmentationTeacherConfig)(**section)
        teacher = loaded_teacher(resolve_teacher(role, cfg, allow_download=False), args.device)  # kept for the run
        if args.device.startswith("cuda"):
            torch.cuda.reset_peak_memory_stats()
        bare = bare_seconds(teacher, images, args.batch, args.device, args.tokens)
        memory = (f", peak GPU memory {torch.cuda.max_memory_allocated() / 2**30:.1f} GiB at batch {args.batch}"
                  if args.device.startswith("cuda") else "")
        overrides = [f"input.manifest={data / 'manifest.jsonl'}", f"input.root={data}", "input.kind=manifest",
                     "engine.scheduler=threads", "engine.workers=1", f"engine.device={args.device}",
                     f"engine.batch_size={args.batch}", f"output.shard_size={args.images}",
                     f"keypoints.num_homographies={args.homographies}", f"teachers.cache={work / ('cache-' + arch)}",
                     *[f"teachers.{role}.{key}={value}" for key, value in section.items()]]
        report = run(load_run_config(None, overrides), work / f"out-{arch}", progress=False).report
        assert report["teachers"][role]["computed"] == args.images, json.dumps(report["teachers"])
        labelling = report["timings"]["labelling_s"]
        n = args.images
        print(f"{arch:11s} bare {bare / n:7.3f} s/image | run {labelling / n:7.3f} s/image "
              f"(teacher stage {report['timings']['teacher_s'] / n:.3f}, labels {report['timings']['label_s'] / n:.3f}, "
              f"write {report['timings']['write_s'] / n:.3f}) | overhead {100 * (labelling - bare) / bare:+.1f} %{memory}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
