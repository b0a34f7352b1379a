"""Data-parallel training throughput: the real trainer (labelgen.train.loop.train, DistributedDataParallel over
gloo on CPU, NCCL on CUDA) with 1 rank and with N ranks at the same global batch, in one run, and the cost of
DDP's gradient all-reduce per step.

    python benchmarks/train_ddp.py                          # CPU: GESS, 2 ranks vs 1, global batch 4, 64 x 64
    python benchmarks/train_ddp.py --ranks 4 --batch 8 --crop 128 --steps 10 --threads 1

Per configuration: the median seconds per optimiser step (after --warmup steps; the time between the trainer
asking for consecutive batches, so logging and the per-step collectives are in it) and samples/s = global batch /
step. all-reduce: the median time of one torch.distributed.all_reduce of a buffer the size of every gradient,
among the N ranks (what DDP moves per step, in one bucket instead of its 25 MB ones). overhead: N-rank step
minus the 1-rank step at the per-rank batch (global / N), what each rank computes: the all-reduce, the loss and
stop agreement, and on a CPU the ranks' competition for cores. Batches are synthetic pairs
(labelgen.testing.train_batches); no data is needed.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time

import torch
import torch.multiprocessing as mp

from labelgen.testing.train_batches import synthetic_batches
from labelgen.train.distributed import join, placement_from
from labelgen.train.loop import train
from labelgen.train.model import GESS
from labelgen.train.train_recipe import Config


def _config(args, batch: int) -> Config:
    config = Config()
    config.data.crop = args.crop
    config.train.batch_size, config.train.steps = batch, args.warmup + args.steps
    config.train.tensorboard, config.train.checkpoint_every, config.train.log_every = False, 10**6, 10**6
    return config


def measure(args, batch: int, queue=None, rank: int = 0, ranks: int = 1, port: int = 0) -> dict:
    """Median step seconds of the trainer at global batch `batch` on `ranks` ranks (this process: `rank`)."""
    if ranks > 1:
        os.environ.update(RANK=str(rank), WORLD_SIZE=str(ranks), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                          MASTER_PORT=str(port))
    torch.set_num_threads(args.threads)
    device = torch.device(args.device if ranks == 1 or args.device == "cpu" else f"cuda:{rank}")
    world = join(placement_from(), device)
    config = _config(args, batch)
    torch.manual_seed(0)
    model = GESS(config.model)
    [pairs] = synthetic_batches(1, batch // ranks, hw=(args.crop, args.crop))
    asked: list[float] = []

    def source(epoch, start):
        for _ in range(start, config.train.steps):
            asked.append(time.perf_counter())
            yield pairs

    with tempfile.TemporaryDirectory() as run_dir:
        train(model, source, config, run_dir, device=device, steps_per_epoch=config.train.steps, progress=False,
              world=world)
    step = statistics.median(b - a for a, b in zip(asked[args.warmup:], asked[args.warmup + 1:]))
    result = {"ranks": ranks, "global_batch": batch, "step_s": step, "samples_per_s": batch / step}
    if ranks > 1:
        flat = torch.zeros(sum(p.numel() for p in model.parameters()), device=device)
        times = []
        for _ in range(args.steps):
            torch.distributed.barrier()
            start = time.perf_counter()
            torch.distributed.all_reduce(flat)
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            times.append(time.perf_counter() - start)
        result |= {"allreduce_s": statistics.median(times), "allreduce_mb": flat.numel() * 4 / 2**20}
    world.close()
    if queue is not None and rank == 0:
        queue.put(result)
    return result


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def measure_ranks(args) -> dict:
    context = mp.get_context("spawn")
    queue = context.Queue()
    port = _free_port()
    processes = [context.Process(target=measure, args=(args, args.batch, queue, rank, args.ranks, port))
                 for rank in range(args.ranks)]
    for process in processes:
        process.start()
    result = queue.get(timeout=1800)
    for process in processes:
        process.join()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ranks", type=int, default=2)
    parser.add_argument("--batch", type=int, default=4, help="global batch (pairs)")
    parser.add_argument("--crop", type=int, default=64)
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per rank")
    parser.add_argument("--device", default="cpu", help="cpu, or cuda (rank r on cuda:r)")
    args = parser.parse_args()
    one = measure(args, args.batch)
    per_rank = measure(args, args.batch // args.ranks)
    many = measure_ranks(args)
    report = {"one_rank": one, "one_rank_at_per_rank_batch": per_rank, f"{args.ranks}_ranks": many,
              "speedup": many["samples_per_s"] / one["samples_per_s"],
              "overhead_s_per_step": many["step_s"] - per_rank["step_s"], "device": args.device,
              "threads_per_rank": args.threads, "crop": args.crop}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
