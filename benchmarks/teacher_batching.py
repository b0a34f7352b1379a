"""What batch invariance costs: a teacher's predict() on B same-size images at once against one image at a
time (what teachers/stage.py does for the built-in teachers, which are not batch-invariant), alternated in one
process (batched, one at a time, batched, ...) so the machine's drift falls on both alike.

Run: python benchmarks/teacher_batching.py [--arch moge-vits m2f-swin-t] [--size 120 160] [--batch 4]
     [--tokens 300] [--repeat 3] [--device cpu|cuda]
Prints, per architecture, the median s/image of each way and one at a time / batched (above 1: the cost).
Architectures and random weights as benchmarks/teachers.py.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from teachers import MOGE_ARCHS, SWIN_ARCHS, mask2former_checkpoint, moge_checkpoint

from labelgen.teachers.registry import loaded_teacher, resolve_teacher
from labelgen.teachers.teacher_section import NormalsTeacherConfig, SegmentationTeacherConfig


def teacher_of(arch: str, work: Path, args):
    if arch in MOGE_ARCHS:
        cfg = NormalsTeacherConfig(model="moge", checkpoint=str(moge_checkpoint(arch, work)), num_tokens=args.tokens)
        return loaded_teacher(resolve_teacher("normals", cfg, allow_download=False), args.device)
    checkpoint = mask2former_checkpoint(arch, work, tuple(args.size))
    cfg = SegmentationTeacherConfig(model="mask2former", checkpoint=str(checkpoint))
    return loaded_teacher(resolve_teacher("segmentation", cfg, allow_download=False), args.device)


def seconds_per_image(call, n: int, device: str) -> float:
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    sync()
    start = time.perf_counter()
    call()
    sync()
    return (time.perf_counter() - start) / n


def compare(teacher, images: np.ndarray, args) -> tuple[list[float], list[float]]:
    """s/image of predict() on the whole batch and one image at a time, alternated, args.repeat times each."""
    teacher.predict(images)   # warm-up
    batched, single = [], []
    for _ in range(args.repeat):
        batched.append(seconds_per_image(lambda: teacher.predict(images), len(images), args.device))
        single.append(seconds_per_image(lambda: [teacher.predict(image[None]) for image in images], len(images),
                                        args.device))
    return batched, single


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", nargs="+", default=["moge-vits", "m2f-swin-t"], choices=[*MOGE_ARCHS, *SWIN_ARCHS])
    parser.add_argument("--size", nargs=2, type=int, default=[120, 160], metavar=("H", "W"))
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--tokens", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args()
    torch.set_num_threads(1)   # as a shard task runs
    images = np.random.default_rng(0).integers(0, 256, (args.batch, *args.size, 3), dtype=np.uint8)
    print(f"{args.batch} images {args.size[1]}x{args.size[0]}, device {args.device}, one torch thread")
    with tempfile.TemporaryDirectory() as work:
        for arch in args.arch:
            batched, single = compare(teacher_of(arch, Path(work), args), images, args)
            b, s = statistics.median(batched), statistics.median(single)
            print(f"{arch:11s} batch {args.batch}: {b:.3f} s/image, one at a time {s:.3f} s/image: x{s / b:.2f} "
                  f"(each try: {' '.join(f'{x:.2f}' for x in batched)} / {' '.join(f'{x:.2f}' for x in single)})",
                  flush=True)


if __name__ == "__main__":
    main()
