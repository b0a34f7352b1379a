"""Each teacher stage inside `labelgen run` against the bare model call on the same batches, same process.

Run: python benchmarks/teachers.py [--arch moge-vits m2f-swin-t] [--size 240 320] [--images 4] [--batch 2 [4 ...]]
     [--tokens 600] [--homographies 8] [--device cpu] [--m2f-head random|confident] [--repeats 3] [--seed 1]
Real-size architectures with random weights (the FLOPs of the trained ones): MoGe-2 ViT-S / ViT-L
(moge-vits, moge-vitl) and Mask2Former Swin-T / Swin-L with 200 queries over COCO's 133 classes (m2f-swin-t,
m2f-swin-l), saved as checkpoints and loaded through labelgen's checkpoint path. For each architecture:
  - bare: the model call alone (MoGe infer() told the cameras' FoV / Mask2Former forward) on device-resident
    inputs, forward by forward as the run makes them (one image each: the built-in teachers are not
    batch-invariant), timed before and after the run (the two bound the machine's drift during it);
  - run: `labelgen run` (threads scheduler, one worker, a fresh teacher cache) over a demo scene of the
    same images with only that teacher on: decode, batching, transfer, post-processing, labels (keypoints
    with --homographies), shard writing around the same forwards;
and prints s/image of both, the parts of the run (decode: timings.load_s; preprocessing, host-to-device copy,
forward and post-processing: timed around the teacher's own calls; labels, write: timings.label_s, write_s;
Mask2Former's preprocessing runs in the prefetch thread, beside the forward; MoGe-2's resize is inside its
infer, so in its forward), the stage's own time (report timings.teacher_s), the model calls' time inside the
run (timed around the same call), the overhead (run - forward in the run) / forward in the run (the machine's
drift cancels) and (run - bare) / bare against the mean bare (the figure a user compares with), the minor page
faults per image of the bare forward and of the forward in the run (each thread's: memory the allocator gave
back to the OS and took again) and, on CUDA, the peak GPU memory per bare forward
(torch.cuda.max_memory_allocated) and the run report's teachers.<role>.peak_gpu_mib. For Mask2Former it also times the panoptic
post-processing alone on the same outputs, labelgen's (teachers/panoptic.py) and transformers', and the
preprocessing alone, labelgen's (teachers/preprocess.py) and transformers' PIL processor. --m2f-head
confident makes every query claim a class (random weights keep none above the 0.8 threshold): the
post-processing's worst case, all 200 queries kept. Goal: overhead at most 10 % of the forward. With
--repeats N the bare / run / bare measure is made N times: each figure is the median of the N, with its
spread (max - min) beside it.
MegaDepth sizes on CUDA: --size 768 1024 --tokens 1200 --images 32 --batch 4 (benchmarks/device_teachers.sh).
"""
from __future__ import annotations

import argparse
import json
import resource
import signal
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
from labelgen.teachers.moge import fov_x_degrees
from labelgen.teachers.panoptic import panoptic_segments
from labelgen.teachers.registry import loaded_teacher, resolve_teacher
from labelgen.teachers.teacher_section import NormalsTeacherConfig, SegmentationTeacherConfig

# DINOv2 backbones from MoGe's own table; neck and heads follow MoGe-2's layout (5 levels, conv-transpose
# upsampling), the backbone holding almost all of the FLOPs
MOGE_ARCHS = {"moge-vits": ("dinov2_vits14", [384, 192, 96, 64, 32]),
              "moge-vitl": ("dinov2_vitl14", [1024, 512, 256, 128, 64])}
SWIN_ARCHS = {"m2f-swin-t": (96, [2, 2, 6, 2], [3, 6, 12, 24], 7), "m2f-swin-l": (192, [2, 2, 18, 2], [6, 12, 24, 48], 12)}


def moge_checkpoint(arch: str, folder: Path, seed: int = 1) -> Path:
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
    torch.manual_seed(seed)
    torch.save({"model_config": config, "model": MoGeModel(**config).state_dict()}, path)
    return path


def mask2former_checkpoint(arch: str, folder: Path, hw: tuple[int, int], confident: bool = False,
                           seed: int = 1) -> Path:
    from transformers import Mask2FormerConfig, Mask2FormerForUniversalSegmentation, SwinConfig
    from transformers.models.mask2former.image_processing_pil_mask2former import Mask2FormerImageProcessorPil

    embed, depths, heads, window = SWIN_ARCHS[arch]
    swin = SwinConfig(embed_dim=embed, depths=depths, num_heads=heads, window_size=window,
                      out_features=["stage1", "stage2", "stage3", "stage4"])
    names = {k: f"class{k}" for k in range(133)}
    config = Mask2FormerConfig(backbone_config=swin, num_queries=200, use_pretrained_backbone=False, id2label=names,
                               label2id={v: k for k, v in names.items()})
    path = folder / (arch + ("-confident" if confident else ""))
    torch.manual_seed(seed)
    model = Mask2FormerForUniversalSegmentation(config)
    if confident:  # as tests/teachers/tiny.py: each query's top class far above the others and "no object"
        with torch.no_grad():
            model.class_predictor.weight.mul_(40.0)
            model.class_predictor.bias[-1] = -40.0
    model.save_pretrained(path)
    # inputs at the images' own size (COCO panoptic checkpoints resize to a shortest edge of 800)
    Mask2FormerImageProcessorPil(size={"shortest_edge": min(hw), "longest_edge": max(hw)}).save_pretrained(path)
    return path


def bare_seconds(teacher, images: np.ndarray, Ks: np.ndarray, batch: int, device: str,
                 tokens: int) -> tuple[float, float, int, list]:
    """(seconds of the model calls alone over `images` in batches, inputs already on the device (one warm-up),
    their CPU seconds and minor page faults (this thread's), the peak GPU MiB of each batch (None on the CPU)). MoGe-2 is told each
    camera's FoV from Ks (B, 3, 3), as the run's teacher is (teachers/moge.py: predict with K)."""
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    if hasattr(teacher, "infer"):    # MoGe-2
        fp16 = device.startswith("cuda")
        batches = [(torch.from_numpy(images[k:k + batch]).to(device).permute(0, 3, 1, 2).float() / 255,
                    torch.as_tensor(fov_x_degrees(Ks[k:k + batch], images.shape[2]), device=device))
                   for k in range(0, len(images), batch)]
        call = lambda x: teacher.model.infer(x[0], num_tokens=tokens, use_fp16=fp16, fov_x=x[1])
    else:                             # Mask2Former
        batches = [mask2former_inputs(teacher, images[k:k + batch]) for k in range(0, len(images), batch)]

        def call(inputs):
            with torch.inference_mode(), autocast(device, teacher.cfg.precision):
                return teacher.model(**inputs)
    call(batches[0])
    sync()
    seconds, cpu, faults, peaks = 0.0, 0.0, 0, []
    for x in batches:
        with peak_memory(device) as peak:
            start, start_cpu, start_faults = time.perf_counter(), time.thread_time(), thread_faults()
            call(x)
            sync()
            seconds += time.perf_counter() - start
            cpu += time.thread_time() - start_cpu
            faults += thread_faults() - start_faults
        peaks.append(peak["mib"])
    return seconds, cpu, faults, peaks


def thread_faults() -> int:
    """This thread's minor page faults so far (pages the kernel mapped in on first touch)."""
    return resource.getrusage(resource.RUSAGE_THREAD).ru_minflt


class TimedParts:
    """Wraps the calls each part of a teacher's work goes through, adding up their seconds per part (each
    synchronised on CUDA): "forward" (MoGe infer / Mask2Former forward: the forward inside the run, on the
    run's own batches, so the machine's drift cancels), "copy" (host-to-device), "prepare" (Mask2Former's
    preprocessing, copy included), "predict" (the teacher's whole call, copy and forward included: MoGe-2's
    post-processing is what is left) and "panoptic" (Mask2Former's post-processing)."""

    def __init__(self, teacher, device: str):
        import labelgen.teachers.mask2former as mask2former_module
        import labelgen.teachers.moge as moge_module

        moge = hasattr(teacher, "infer")
        # in torch on the device (teachers/preprocess.py, copy inside), or transformers' processor before it
        self.torch_preprocess = not moge and hasattr(teacher, "preprocess")
        copy_in = moge_module if moge else mask2former_module
        if self.torch_preprocess:
            import labelgen.teachers.preprocess as copy_in
        targets = [("forward", teacher.model, "infer" if moge else "forward"), ("predict", teacher, "predict"),
                   ("copy", copy_in, "to_device")]
        if not moge:
            targets += [("prepare", teacher, "preprocess" if self.torch_preprocess else "processor"),
                        ("panoptic", mask2former_module, "panoptic_segments")]
        self.targets = [(part, owner, name) for part, owner, name in targets if hasattr(owner, name)]
        self.seconds = {part: 0.0 for part, _, _ in targets}
        self.cpu_seconds = {part: 0.0 for part, _, _ in targets}   # of the calling thread
        self.faults = {part: 0 for part, _, _ in targets}          # minor page faults, of the calling thread
        self.images = 0                                            # given to predict: one forward each
        self.sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
        self.patched = []

    def _timed(self, part: str, original):
        def call(*args, **kwargs):
            self.sync()
            start, start_cpu, start_faults = time.perf_counter(), time.thread_time(), thread_faults()
            result = original(*args, **kwargs)
            self.sync()
            self.images += len(args[0]) if part == "predict" else 0
            self.seconds[part] += time.perf_counter() - start
            self.cpu_seconds[part] += time.thread_time() - start_cpu
            self.faults[part] += thread_faults() - start_faults
            return result
        return call

    def __enter__(self):
        for part, owner, name in self.targets:
            original = getattr(owner, name)
            self.patched.append((owner, name, original, name in vars(owner)))
            setattr(owner, name, self._timed(part, original))
        return self

    def __exit__(self, *exc):
        for owner, name, original, own in reversed(self.patched):
            setattr(owner, name, original) if own else delattr(owner, name)
        self.patched.clear()

    def parts(self) -> dict[str, float]:
        """Seconds of preprocessing, copy, forward, post-processing (the teacher's calls only)."""
        s = self.seconds
        if "prepare" in s:  # Mask2Former
            return {"preprocess": s["prepare"] - (s["copy"] if self.torch_preprocess else 0.0), "copy": s["copy"],
                    "forward": s["forward"],
                    "post": s["panoptic"]}
        return {"preprocess": 0.0, "copy": s["copy"], "forward": s["forward"],
                "post": s["predict"] - s["forward"] - s["copy"]}


class LabellingCpu:
    """The process's CPU seconds (every thread's: the shard task's, its reader's and prefetch's, dask's) while
    `labelgen run` labels (engine.run._schedule, the span of timings.labelling_s): what the run costs the CPU,
    overlapped or not, beside the forward's CPU seconds; other processes on the machine do not move it."""

    def __init__(self):
        import labelgen.engine.run as run_module

        self.module, self.seconds = run_module, 0.0

    def __enter__(self):
        original = self.module._schedule

        def schedule(*args, **kwargs):
            start = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds += time.process_time() - start
        self.module._schedule = schedule
        self.original = original
        return self

    def __exit__(self, *exc):
        self.module._schedule = self.original


class ForwardEvents:
    """CUDA events recorded around each model call (MoGe infer / Mask2Former forward) on the calling thread's
    stream, without synchronising, so the run is left as it is: busy_seconds() after the run is the GPU's time
    from each call's first kernel to its last, summed (gaps inside a call, where the GPU waits for the CPU to
    launch, count as busy; the preprocessing and post-processing kernels outside the calls do not)."""

    def __init__(self, teacher):
        self.module = teacher.model
        self.name = "infer" if hasattr(teacher, "infer") else "forward"
        self.events = []

    def __enter__(self):
        original = getattr(self.module, self.name)

        def call(*args, **kwargs):
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            start.record()
            result = original(*args, **kwargs)
            end.record()
            self.events.append((start, end))
            return result
        setattr(self.module, self.name, call)
        return self

    def __exit__(self, *exc):
        delattr(self.module, self.name)

    def busy_seconds(self) -> float:
        torch.cuda.synchronize()
        return sum(start.elapsed_time(end) for start, end in self.events) / 1000


def mask2former_inputs(teacher, images: np.ndarray) -> dict:
    """The inputs the run gives the model (labelgen's torch preprocessing, or the processor's before it)."""
    if hasattr(teacher, "prepare_inputs"):
        return teacher.prepare_inputs(images)
    return {k: v.to(teacher.device) for k, v in teacher.processor(images=list(images), return_tensors="pt").items()}


def preprocessing_seconds(teacher, images: np.ndarray, batch: int, device: str) -> tuple[float | None, float]:
    """(labelgen's torch preprocessing seconds, or None before it; transformers' PIL processor seconds) over
    the images in batches of `batch`, inputs on the device (synchronised on CUDA)."""
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    ours = None
    if hasattr(teacher, "prepare_inputs"):
        start = time.perf_counter()
        for k in range(0, len(images), batch):
            teacher.prepare_inputs(images[k:k + batch])
        sync()
        ours = time.perf_counter() - start
    start = time.perf_counter()
    for k in range(0, len(images), batch):
        {key: v.to(device) for key, v in teacher.processor(images=list(images[k:k + batch]), return_tensors="pt").items()}
    sync()
    return ours, time.perf_counter() - start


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
    parser.add_argument("--repeats", type=int, default=3, help="bare / run / bare measures; the median is shown")
    parser.add_argument("--seed", type=int, default=1,
                        help="of the random weights (MoGe-2 ViT-S's outputs of seed 0 are refused by the run)")
    args = parser.parse_args()
    warnings.filterwarnings("ignore", "In CPU autocast", UserWarning)  # MoGe's fp32 autocast, declined on the CPU
    torch.set_num_threads(1)  # as in a shard task (labelgen.engine.stages.pack: one thread per task)
    # the checkpoints are GBs at real size: the folder goes when the benchmark ends, also when a time limit
    # stops it (timeout's SIGTERM, as in benchmarks/device_teachers.sh, then unwinds like an exception)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    with tempfile.TemporaryDirectory(prefix="labelgen-teachers-bench-") as work:
        benchmark(args, Path(work))
    sys.stdout.flush()


def benchmark(args, work: Path) -> None:
    """Every --arch at every --batch, with the demo scene and checkpoints made in work."""
    data = work / "data"
    make_demo_dataset(data, n_scenes=1, n_images=args.images, size=tuple(args.size))
    indexed = index_megadepth(data, scene_info=SCENE_INFO_DIR, trust_pickle=True)
    indexed.write(data / "manifest.jsonl")
    images = np.stack([read_image_file(data / r.image)[0] for r in indexed.records])
    Ks = np.stack([r.K for r in indexed.records])
    print(f"{args.images} images {args.size[1]}x{args.size[0]}, device {args.device}, one torch thread, "
          f"Mask2Former head {args.m2f_head}")
    for arch in args.arch:
        checkpoint = (moge_checkpoint(arch, work, seed=args.seed) if arch in MOGE_ARCHS else
                      mask2former_checkpoint(arch, work, tuple(args.size), args.m2f_head == "confident", args.seed))
        for batch in args.batch:
            measure(arch, checkpoint, batch, images, Ks, data, work, args)


FIGURES = [("bare before", "bare_before"), ("bare after", "bare_after"), ("run", "run"),
           ("  decode", "load_s"), ("  preprocessing", "preprocess"), ("  host-to-device copy", "copy"),
           ("  forward (in the run)", "forward"), ("  post-processing", "post"), ("  labels", "label_s"),
           ("  write", "write_s"), ("teacher stage", "teacher_s"), ("CPU seconds: bare (mean)", "bare_cpu"),
           ("CPU seconds: forward in the run", "forward_cpu"), ("CPU seconds: run, all threads", "run_cpu"),
           ("minor page faults: bare (mean)", "bare_faults"), ("minor page faults: forward in the run", "forward_faults")]


def labelgen_run(role: str, section: dict, batch: int, data: Path, out: Path, args) -> dict:
    """The report of `labelgen run` over the demo scene into out, only that teacher on, a fresh teacher cache."""
    overrides = [f"input.manifest={data / 'manifest.jsonl'}", f"input.root={data}", "input.kind=manifest",
                 "engine.scheduler=threads", "engine.workers=1", f"engine.device={args.device}",
                 f"engine.batch_size={batch}", f"output.shard_size={args.images}",
                 f"keypoints.num_homographies={args.homographies}", f"teachers.cache={out / 'cache'}",
                 *[f"teachers.{role}.{key}={value}" for key, value in section.items()]]
    return run(load_run_config(None, overrides), out / "out", progress=False).report


def one_measure(teacher, role: str, section: dict, batch: int, images: np.ndarray, Ks: np.ndarray, data: Path,
                out: Path, args) -> tuple[dict, dict]:
    """(s/image of the bare forward before and after, the run and its parts; the run's report) of one
    bare / run / bare measure. The bare forwards are the run's: one image each unless the teacher is
    batch_invariant (teachers/stage.py)."""
    per_forward = batch if getattr(teacher, "batch_invariant", False) else 1
    before, before_cpu, before_faults, peaks = bare_seconds(teacher, images, Ks, per_forward, args.device, args.tokens)
    with TimedParts(teacher, args.device) as parts, LabellingCpu() as labelling:
        report = labelgen_run(role, section, batch, data, out / "run", args)
    after, after_cpu, after_faults, _ = bare_seconds(teacher, images, Ks, per_forward, args.device, args.tokens)
    # every image had its forward; random weights may make outputs the run refuses (counted, still timed)
    if parts.images != args.images:
        raise SystemExit(f"the run made forwards of {parts.images} images for {args.images} (a batch redone image by "
                         f"image: the random weights' outputs refused?), not comparable with the bare; try another "
                         f"--seed. Teachers: {json.dumps(report['teachers'])}")
    timings, n = report["timings"], args.images
    seconds = {"bare_before": before, "bare_after": after, "run": timings["labelling_s"], **parts.parts(),
               **{key: timings[key] for key in ("load_s", "label_s", "write_s", "teacher_s")}}
    figures = {key: value / n for key, value in seconds.items()}
    bare = (before + after) / 2
    figures["vs_forward"] = 100 * (seconds["run"] - seconds["forward"]) / seconds["forward"]
    figures["vs_bare"] = 100 * (seconds["run"] - bare) / bare
    figures["forward_vs_bare"] = 100 * (seconds["forward"] - bare) / bare
    bare_cpu, forward_cpu = (before_cpu + after_cpu) / 2, parts.cpu_seconds["forward"]
    figures.update(bare_cpu=bare_cpu / n, forward_cpu=forward_cpu / n, run_cpu=labelling.seconds / n,
                   bare_faults=(before_faults + after_faults) / 2 / n, forward_faults=parts.faults["forward"] / n,
                   cpu_vs_bare=100 * (labelling.seconds - bare_cpu) / bare_cpu,
                   forward_cpu_vs_bare=100 * (forward_cpu - bare_cpu) / bare_cpu)
    # the run over its own forward (wall: drift cancels) times its forward over the bare (CPU: waiting cancels)
    figures["vs_bare_steady"] = 100 * (seconds["run"] / seconds["forward"] * forward_cpu / bare_cpu - 1)
    figures["peaks"] = peaks
    figures["refused"] = n - report["teachers"].get(role, {}).get("computed", 0)
    if args.device.startswith("cuda"):  # a second run, unsynchronised: TimedParts' synchronising moves the GPU's idle time
        with ForwardEvents(teacher) as events:
            busy_report = labelgen_run(role, section, batch, data, out / "run-busy", args)
        figures["gpu_busy"] = 100 * events.busy_seconds() / busy_report["timings"]["teacher_s"]
    return figures, report


def measure(arch: str, checkpoint: Path, batch: int, images: np.ndarray, Ks: np.ndarray, data: Path, work: Path,
            args) -> None:
    """One architecture at one batch size: --repeats bare / run / bare measures, post-processing; prints the
    median of each figure and its spread (max - min)."""
    moge = arch in MOGE_ARCHS
    role = "normals" if moge else "segmentation"
    section = {"model": "moge" if moge else "mask2former", "checkpoint": str(checkpoint), "batch_size": batch}
    if moge:
        section["num_tokens"] = args.tokens
    cfg = (NormalsTeacherConfig if moge else SegmentationTeacherConfig)(**section)
    teacher = loaded_teacher(resolve_teacher(role, cfg, allow_download=False), args.device)  # kept for the run
    measures = [one_measure(teacher, role, section, batch, images, Ks, data, work / f"{arch}-{batch}-{k}", args)
                for k in range(args.repeats)]
    figures = [figures for figures, _ in measures]

    def stat(key: str) -> tuple[float, float]:
        values = [f[key] for f in figures]
        return float(np.median(values)), max(values) - min(values)

    refused = max(f["refused"] for f in figures)
    print(f"\n{arch} batch {batch}: median of {args.repeats} (spread = max - min), s/image"
          + (f"; the run refused up to {refused} of {args.images} outputs of the random weights (timed all the same)"
             if refused else ""))
    print("| figure | median | spread |\n|---|---|---|")
    for label, key in FIGURES:
        digits = 0 if key.endswith("faults") else 4   # counts per image, else seconds per image
        print(f"| {label} | {stat(key)[0]:.{digits}f} | {stat(key)[1]:.{digits}f} |")
    percents = [("run vs the mean bare", "vs_bare"), ("run vs its own forward", "vs_forward"),
                ("forward in the run vs the mean bare", "forward_vs_bare"),
                ("run's CPU seconds vs the bare's", "cpu_vs_bare"),
                ("forward in the run vs the bare, CPU seconds", "forward_cpu_vs_bare"),
                ("run vs the bare on a steady machine: (run / its forward, wall) x (its forward / bare, CPU)",
                 "vs_bare_steady")]
    if args.device.startswith("cuda"):
        percents.append(("GPU busy (CUDA events) of the teacher stage's wall time (goal >= 90 %)", "gpu_busy"))
    for label, key in percents:
        median, spread = stat(key)
        print(f"| {label} | {median:+.1f} % | {spread:.1f} points ({', '.join(f'{f[key]:+.1f}' for f in figures)}) |")
    if args.device.startswith("cuda"):
        peak_run = measures[-1][1]["teachers"][role].get("peak_gpu_mib", 0)
        print(f"peak GPU MiB per bare batch of {batch}: {', '.join(f'{p:.0f}' for p in figures[-1]['peaks'])}; "
              f"in the run: {peak_run:.0f}")
    if not moge:
        n = args.images
        ours, theirs = preprocessing_seconds(teacher, images, batch, args.device)
        print(f"preprocessing alone {'-' if ours is None else f'{ours / n:.4f}'} s/image (labelgen, torch on "
              f"{args.device}) against {theirs / n:.4f} (transformers' PIL processor)")
        ours, theirs, found = post_processing_seconds(teacher, images, batch, args.device)
        print(f"panoptic post-processing {ours / n:.4f} s/image (labelgen) against {theirs / n:.4f} "
              f"(transformers), {found} segments")


if __name__ == "__main__":
    main()
