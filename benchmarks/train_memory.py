"""Memory and time of a GESS training step on real pairs (a `labelgen run` output), and what backward keeps.

    python benchmarks/train_memory.py --data out/demo --crop 400 --batch 2 --steps 2
    python benchmarks/train_memory.py --data out/demo --crop 128 --batch 2 --breakdown   # saved tensors by module
    PYTHONPATH=/path/to/other/checkout python benchmarks/train_memory.py ...          # compare another tree

Each setting runs in this process: peak resident memory (ru_maxrss) covers the data loading, the model and
every step. --breakdown counts, per module, the bytes autograd saves for backward during one forward pass
(the activations a step holds at its peak), each storage once.
"""
from __future__ import annotations

import argparse
import collections
import json
import resource
import time

import torch

from labelgen.train.data import PairDataset, collate
from labelgen.train.losses import GESSLoss
from labelgen.train.model import GESS
from labelgen.train.train_recipe import Config


def pair_batch(data: str, crop: int, batch: int) -> dict:
    config = Config()
    config.data.crop = crop
    dataset = PairDataset.from_config(data, config.data)
    return collate([dataset[k % len(dataset)] for k in range(batch)])


def saved_by_module(model, loss_fn, batch, images) -> dict[str, int]:
    """{module name (or "loss"): bytes autograd saves for backward} of one forward pass and loss."""
    names = {module: name or type(module).__name__ for name, module in model.named_modules()}
    stack, seen, saved = [], set(), collections.Counter()

    def leave(module, inputs, output) -> None:  # a forward hook that returned the name would replace the output
        stack.pop()

    hooks = [m.register_forward_pre_hook(lambda m, _: stack.append(names[m])) for m in model.modules()]
    hooks += [m.register_forward_hook(leave) for m in model.modules()]

    def pack(tensor):
        storage = tensor.untyped_storage()
        if storage.data_ptr() not in seen:
            seen.add(storage.data_ptr())
            saved[stack[-1] if stack else "loss"] += storage.nbytes()
        return tensor

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda tensor: tensor):
        loss_fn(model(images), batch)
    for hook in hooks:
        hook.remove()
    return dict(saved)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="labelgen output folder (shards + pairs)")
    parser.add_argument("--crop", type=int, default=400)
    parser.add_argument("--batch", type=int, default=8, help="pairs per batch")
    parser.add_argument("--steps", type=int, default=2, help="timed steps (after one warm-up)")
    parser.add_argument("--breakdown", action="store_true", help="saved-for-backward bytes by module instead")
    args = parser.parse_args()
    torch.manual_seed(0)
    config = Config()
    model, loss_fn = GESS(config.model).train(), GESSLoss(config.loss)
    batch = pair_batch(args.data, args.crop, args.batch)
    images = torch.cat([batch["view0"]["image"], batch["view1"]["image"]])
    if args.breakdown:
        saved = saved_by_module(model, loss_fn, batch, images)
        total = sum(saved.values())
        print(json.dumps({"crop": args.crop, "batch_pairs": args.batch, "saved_MiB": round(total / 2**20, 1)}))
        for name, size in sorted(saved.items(), key=lambda item: -item[1])[:12]:
            print(f"  {size / 2**20:8.1f} MiB {100 * size / total:5.1f}%  {name}")
        return
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    times = []
    for step in range(args.steps + 1):
        start = time.perf_counter()
        loss = loss_fn(model(images), batch)["total"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step:
            times.append(time.perf_counter() - start)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"crop": args.crop, "batch_pairs": args.batch, "step_s": round(sorted(times)[len(times) // 2], 2),
                      "peak_rss_GiB": round(peak / 2**30, 2), "threads": torch.get_num_threads()}))


if __name__ == "__main__":
    main()
