"""Training-step and inference throughput of GESS against the MTLDesc-like baseline, in one run.

    python benchmarks/train_step.py                      # CPU: train 256x256 batch 8, inference 480x640
    python benchmarks/train_step.py --device cuda        # adds train 400x400 batch 8 on the GPU
    python benchmarks/train_step.py --steps 5 --threads 4

Batches are synthetic pairs in the PairDataset contract (labelgen.testing.train_batches), so no data is
needed; a batch of B pairs runs 2B images through the model. The paper reports 56 FPS inference
(RTX 4090, 480x640); compare only numbers measured on the same device in the same run.
"""
from __future__ import annotations

import argparse
import json
import time

import torch

from labelgen.testing.train_batches import synthetic_batches
from labelgen.train.losses import GESSLoss
from labelgen.train.model import GESS
from labelgen.train.train_recipe import Config, ModelConfig

VARIANTS = {"baseline": {"backbone": "plain", "utcf": False, "sdak": False}, "gess": {}}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def train_step_time(model, batch, device, steps: int) -> float:
    """Median seconds per optimiser step (one warm-up step first)."""
    loss_fn = GESSLoss(Config().loss)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3, weight_decay=1e-4)
    batch = {k: {kk: v.to(device) for kk, v in part.items()} for k, part in batch.items()}
    images = torch.cat([batch["view0"]["image"], batch["view1"]["image"]])
    model.train()
    times = []
    for i in range(steps + 1):
        _sync(device)
        start = time.perf_counter()
        loss = loss_fn(model(images), batch)["total"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        _sync(device)
        if i:
            times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


@torch.no_grad()
def inference_fps(model, device, hw=(480, 640), runs: int = 3) -> float:
    model.eval()
    image = torch.rand(1, 3, *hw, device=device)
    model(image)
    _sync(device)
    start = time.perf_counter()
    for _ in range(runs):
        model(image)
    _sync(device)
    return runs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=2, help="timed steps per setting (after one warm-up)")
    parser.add_argument("--batch", type=int, default=8, help="pairs per batch")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    sizes = [256] + ([400] if device.type == "cuda" else [])
    results = []
    for name, switches in VARIANTS.items():
        torch.manual_seed(0)
        model = GESS(ModelConfig(**switches)).to(device)
        params = sum(p.numel() for p in model.parameters())
        for size in sizes:
            batch = synthetic_batches(1, args.batch, hw=(size, size), n_points=400)[0]
            seconds = train_step_time(model, batch, device, args.steps)
            results.append({"model": name, "params": params, "device": str(device), "crop": size,
                            "batch_pairs": args.batch, "step_s": round(seconds, 3),
                            "pairs_per_s": round(args.batch / seconds, 2)})
            print(json.dumps(results[-1]), flush=True)
        fps = inference_fps(model, device)
        results.append({"model": name, "device": str(device), "inference_480x640_fps": round(fps, 2),
                        "paper_fps": 56})
        print(json.dumps(results[-1]), flush=True)


if __name__ == "__main__":
    main()
