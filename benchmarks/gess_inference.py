"""Images/s of GESS with its keypoint selection (what `labelgen export-model` ships) in torch (fp32, bf16
autocast), TorchScript and onnxruntime, against OpenCV SIFT on the same images, in one run.

    python benchmarks/gess_inference.py                           # CPU: 480x640 and 768x1024, batch 1 and 8
    python benchmarks/gess_inference.py --device cuda             # torch on the GPU, onnxruntime's CUDA provider
    python benchmarks/gess_inference.py --sizes 480x640 --batches 1 --runs 2 --skip torch-bf16 \
        --work-dir /tmp/gess-bench                                # reuses its exports (ONNX: minutes) next time

The model is the default GESS (pipelines/train_gess.yaml's model), randomly initialised: speed does not depend
on the weights. TorchScript and ONNX files are written by labelgen's own export (labelgen.train.export_model)
from a checkpoint of that model. SIFT runs one image at a time (OpenCV has no batch), on the CPU, with as many
keypoints; its images/s is the same for every batch size. Compare only numbers of the same run.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from labelgen.train.checkpoint import save_checkpoint
from labelgen.train.export_model import export_model
from labelgen.train.model import GESS
from labelgen.train.shipped import ShippedGESS
from labelgen.train.train_recipe import Config

VARIANTS = ("torch-fp32", "torch-bf16", "torchscript", "onnxruntime", "sift")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _median_rate(run, images: torch.Tensor, runs: int) -> float:
    """Images/s of run(images) (one warm-up call first), the median of `runs` timed calls."""
    run(images)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        run(images)
        times.append(time.perf_counter() - start)
    return len(images) / sorted(times)[len(times) // 2]


def _checkpoint(folder: Path) -> Path:
    """A checkpoint of the default, randomly initialised GESS (what export_model reads)."""
    torch.manual_seed(0)
    config = Config()
    state = {"model": GESS(config.model).state_dict(), "optimizer": {}, "step": 0, "epoch": 0, "position": 0,
             "rng": {}, "config": config.to_dict()}
    path = folder / "gess.pt"
    save_checkpoint(path, state)
    return path


def _runners(variants, checkpoint: Path, folder: Path, device: torch.device, top_k: int) -> dict:
    """variant -> f(images (B,3,H,W) CPU tensor) that extracts the features of the batch."""
    from labelgen.train.export import load_model

    shipped = ShippedGESS(load_model(checkpoint, device), top_k, 4).eval()
    runners = {}

    def torch_runner(autocast):
        @torch.no_grad()
        def run(images):
            with autocast():
                shipped(images.to(device))
            _sync(device)
        return run

    if "torch-fp32" in variants:
        runners["torch-fp32"] = torch_runner(contextlib.nullcontext)
    if "torch-bf16" in variants:
        runners["torch-bf16"] = torch_runner(lambda: torch.autocast(device.type, dtype=torch.bfloat16))
    if "torchscript" in variants:
        if not (folder / "gess.ts").is_file():
            export_model(checkpoint, "torchscript", folder / "gess.ts", top_k=top_k)
        traced = torch.jit.load(str(folder / "gess.ts"), map_location=device)

        @torch.no_grad()
        def run_traced(images):
            traced(images.to(device))
            _sync(device)
        runners["torchscript"] = run_traced
    if "onnxruntime" in variants:
        import onnxruntime

        if not (folder / "gess.onnx").is_file():
            started = time.perf_counter()
            export_model(checkpoint, "onnx", folder / "gess.onnx", top_k=top_k)
            print(json.dumps({"onnx_export_s": round(time.perf_counter() - started, 1)}), flush=True)
        providers = (["CUDAExecutionProvider"] if device.type == "cuda" else []) + ["CPUExecutionProvider"]
        session = onnxruntime.InferenceSession(str(folder / "gess.onnx"), providers=providers)
        runners["onnxruntime"] = lambda images: session.run(None, {"image": images.numpy()})
    if "sift" in variants:
        import cv2

        sift = cv2.SIFT_create(nfeatures=top_k)

        def run_sift(images):
            for image in images:
                gray = cv2.cvtColor((image.permute(1, 2, 0).numpy() * 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)
                sift.detectAndCompute(gray, None)
        runners["sift"] = run_sift
    return runners


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu", help="torch (and onnxruntime) device: cpu or cuda")
    parser.add_argument("--sizes", nargs="+", default=["480x640", "768x1024"], metavar="HxW")
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 8])
    parser.add_argument("--runs", type=int, default=3, help="timed calls per setting (after one warm-up)")
    parser.add_argument("--top-k", type=int, default=2048)
    parser.add_argument("--skip", nargs="*", default=[], choices=VARIANTS, help="variants left out")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch default)")
    parser.add_argument("--work-dir", type=Path, help="keep the checkpoint and exported files here and reuse "
                                                      "them in a later run (default: a temporary folder)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    variants = [v for v in VARIANTS if v not in args.skip]
    with contextlib.ExitStack() as stack:
        folder = args.work_dir or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        folder.mkdir(parents=True, exist_ok=True)
        checkpoint = folder / "gess.pt" if (folder / "gess.pt").is_file() else _checkpoint(folder)
        runners = _runners(variants, checkpoint, folder, device, args.top_k)
        for size in args.sizes:
            h, w = (int(v) for v in size.split("x"))
            for batch in args.batches:
                images = torch.rand(batch, 3, h, w, generator=torch.Generator().manual_seed(0))
                rates = {name: _median_rate(run, images, args.runs) for name, run in runners.items()}
                base = rates.get("torch-fp32")
                ratios = {k: float(f"{v / base:.3g}") for k, v in rates.items()} if base else None
                print(json.dumps({"device": str(device), "size": size, "batch": batch,
                                  "threads": torch.get_num_threads(),
                                  "images_per_s": {k: float(f"{v:.3g}") for k, v in rates.items()},
                                  "vs_torch_fp32": ratios}), flush=True)


if __name__ == "__main__":
    main()
