"""The two heavy stages batched on CUDA at long side 1024 (1024x768), with the CPU figures of the same run.

Run: python benchmarks/gpu_stages.py [--batch 8] [--repeats 3] [--homographies 16] [--device cuda]
(--device cpu runs the batched torch code on the CPU instead: slow, but it exercises the GPU code path).
Prints images/s for
  - the label math: labelgen.compute_labels_batch on depth/K/classes tensors already on the device (GPU) and
    on numpy arrays, one thread (CPU),
  - the keypoint stage: keypoints_torch.detect_keypoints_batch (RGB uint8 in, keypoints out: gray conversion,
    upload and download included) on the device (GPU), and keypoints.detect_keypoints, one thread (CPU).
Without CUDA it says so and prints the CPU figures only.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from keypoints import demo_image
from label_ops import synthetic_depth

from labelgen import compute_labels_batch
from labelgen.ops.keypoints import KeypointConfig, detect_keypoints
from labelgen.ops.keypoints_torch import detect_keypoints_batch

H, W = 768, 1024


def images_per_second(fn, images: int, repeats: int, sync=lambda: None) -> float:
    """images / s of fn (which handles ``images`` images), best of ``repeats`` after a warm-up call."""
    fn()
    sync()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - start)
    return images / best


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--homographies", type=int, default=16)
    parser.add_argument("--device", default="cuda")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    depth, K, classes = synthetic_depth(H, W)
    image = demo_image((H, W))
    config = KeypointConfig(num_homographies=args.homographies)
    print(f"{W}x{H}, {args.homographies} homographies, batch {args.batch}, best of {args.repeats}")

    label_cpu = images_per_second(lambda: compute_labels_batch(depth[None], K[None], classes=classes[None]), 1,
                                  args.repeats)
    keypoints_cpu = images_per_second(lambda: detect_keypoints(image, config), 1, args.repeats)
    print(f"  CPU, 1 thread: label math {label_cpu:6.1f} images/s, keypoint stage {keypoints_cpu:6.2f} images/s")
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print(f"  no cuda: device {args.device!r} is not available here, CPU figures only")
        return
    on_gpu = device.type == "cuda"
    name = torch.cuda.get_device_name(device) if on_gpu else f"batched torch on {device}"
    sync = (lambda: torch.cuda.synchronize(device)) if on_gpu else (lambda: None)
    d = torch.tensor(np.stack([depth] * args.batch), device=device)
    k = torch.tensor(np.stack([K] * args.batch), device=device)
    c = torch.tensor(np.stack([classes] * args.batch), device=device)
    label_gpu = images_per_second(lambda: compute_labels_batch(d, k, classes=c), args.batch, args.repeats, sync)
    images = [image] * args.batch
    keypoints_gpu = images_per_second(lambda: detect_keypoints_batch(images, config, device), args.batch,
                                      args.repeats, sync)
    memory = f"; peak memory {torch.cuda.max_memory_allocated(device) / 2**30:.1f} GiB" if on_gpu else ""
    print(f"  {name}: label math {label_gpu:6.1f} images/s ({label_gpu / label_cpu:.1f}x the CPU), keypoint "
          f"stage {keypoints_gpu:6.2f} images/s ({keypoints_gpu / keypoints_cpu:.2f}x the CPU){memory}")


if __name__ == "__main__":
    main()
