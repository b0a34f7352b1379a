"""`labelgen run`, `labelgen verify`, `labelgen inspect`."""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ConfigError
from ..output_layout import LOG_FILE, REPORT_FILE, TEACHER_CACHE_DIR
from .problems import failures_words, hint_lines, problem_line, split_index_problems


def _run_overrides(args) -> dict:
    """Dedicated flags as config entries (--set still wins)."""
    inputs, output, engine, cluster = {}, {}, {}, {}
    if args.root:
        inputs["root"] = args.root
    if args.manifest:
        inputs["manifest"] = args.manifest
    if args.shard_size is not None:  # 0 too: validate() refuses it rather than the default replacing it
        output["shard_size"] = args.shard_size
    for key in ("limit", "workers", "device", "scheduler"):
        if getattr(args, key) is not None:
            engine[key] = getattr(args, key)
    if args.cluster:
        cluster["kind"] = args.cluster
    if args.cluster_config:
        cluster["config_file"] = args.cluster_config
    if cluster:
        engine["cluster"] = cluster
    teachers = {"cache": args.teacher_cache} if args.teacher_cache else {}
    sections = {"input": inputs, "output": output, "engine": engine, "teachers": teachers}
    return {k: v for k, v in sections.items() if v}


def _compiles_kernels(config, executor) -> bool:
    """Whether this run's workers (local ones: they share this machine's numba cache) will compile kernels
    the cache lacks, which keeps them silent for tens of seconds."""
    from .startup import KERNEL_MODULES, KEYPOINT_KERNEL_MODULES, uncached_kernel_modules

    if not executor.runs_here:
        return False
    modules = KERNEL_MODULES + (KEYPOINT_KERNEL_MODULES if config.keypoints.enabled else ())
    return bool(uncached_kernel_modules(modules))


def summary_line(result) -> str:
    """The last line of `labelgen run` (a RunResult): what was written, what a resume kept, the throughput."""
    report, timings = result.report, result.report["timings"]
    written = f"{report['samples_written']}/{report['samples_total']} samples"
    failed = failures_words(report)
    resumed = report.get("shards_resumed", 0)
    if result.beyond_limit:
        samples, shards = result.beyond_limit
        limit = report["config"]["engine"]["limit"]
        failed += (f"; --limit {limit} selected the first {limit} samples, and the index also keeps the {samples} "
                   f"samples of {shards} shard(s) an earlier run wrote in full, which the limit cuts or leaves out")
    if result.complete and resumed and resumed == report["num_shards"]:
        return (f"labelgen run: all {resumed} shard(s) already complete; nothing to do ({written}, {failed}) "
                f"-> {result.out_dir}")
    kept = (f" ({report['samples_resumed']} samples in {resumed} of them resumed from an earlier run)"
            if resumed else "")
    return (f"labelgen run: {written} in {report['num_shards']} shard(s){kept}, {failed}, "
            f"{report['samples_per_s']:.2f} samples/s over {timings['labelling_s']:.2f} s of labelling (apart from "
            f"it: index {timings['index_s']:.2f} s and workers ready {timings['start_up_s']:.2f} s after the start, "
            f"finalize {result.finalize_s:.2f} s) -> {result.out_dir}")


def _cmd_run(args) -> int:
    from .interrupts import RunInterrupted, signals_interrupt_the_run

    with signals_interrupt_the_run():
        try:
            return _run_command(args)
        except RunInterrupted as stop:
            print(f"labelgen run: {stop.line()}", file=sys.stderr, flush=True)
            return stop.exit_code


def _run_command(args) -> int:
    from .engine_section import peek_engine
    from .executors import executor_for
    from .startup import loading_for_good

    recipe = Path(args.pipeline)
    if not recipe.is_file():
        raise ConfigError("no such recipe file", path=recipe, hint="see pipelines/*.yaml")
    extra = _run_overrides(args)
    engine = peek_engine(recipe, args.set, extra)
    if engine is not None:  # first: the workers' imports overlap everything up to the cluster's start
        executor_for(engine, args.out).prestart_workers()
    with loading_for_good():  # the recipe's classes import the label stages: no collections inside
        from .run_recipe import load_run_config

        config = load_run_config(recipe, args.set, extra=extra)
        from .run import run
    executor = executor_for(config.engine, args.out)
    if _compiles_kernels(config, executor):
        print("labelgen run: compiling labelgen's kernels for this machine, once (a minute or so; later runs "
              "load them in a second)", flush=True)
    waits = executor.startup_wait()
    if waits:
        print(f"labelgen run: {waits}", flush=True)
    result = run(config, args.out, overwrite=args.overwrite, progress=not args.no_progress, verbose=args.verbose,
                 on_start=lambda plan: print(plan.line(), flush=True))
    report = result.report
    left_out, other = split_index_problems(report)
    print(summary_line(result))
    if report.get("depth_scale"):
        from ..io.sfm_scale import scale_line

        print(f"  depth scale: {scale_line(report['depth_scale'])} ({REPORT_FILE} depth_scale)")
    shown = [*other, *left_out, *report["failures"]][:10]  # a whole file refused first: it costs most
    for line in [*map(problem_line, shown), *hint_lines(shown)]:
        print(f"  {line}")
    if not result.complete:
        print("labelgen run: some shards failed; rerun the same command to retry them", file=sys.stderr)
        return 1
    if report["samples_total"] == 0:
        source = config.input.manifest or report["data_root"]
        found = (f"; see the index problems above and OUT/{REPORT_FILE}" if other else
                 " (an empty manifest, a scene_info folder without npz files, or every scene filtered out)")
        print(f"labelgen run: no sample to label: {source} names none{found}", file=sys.stderr)
        return 1
    if report["samples_written"] == 0:
        root = report["data_root"]
        if config.input.manifest and not config.input.root:
            root += " (the manifest's folder: pass --root DIR if the manifest's paths are relative to another)"
        print(f"labelgen run: no sample could be labelled; the samples' paths were read under {root}; see the "
              f"failures above and OUT/{REPORT_FILE}", file=sys.stderr)
        return 1
    return 0


def _cmd_verify(args) -> int:
    from ..shards.verify import verify_dataset

    problems = verify_dataset(args.out, deep=args.deep)
    for problem in problems:
        print(problem)
    print(f"labelgen verify: {'OK' if not problems else f'{len(problems)} problem(s)'} ({args.out})")
    return 1 if problems else 0


def _cmd_inspect(args) -> int:
    from .inspect import inspect_dataset

    print(inspect_dataset(args.out))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="label a dataset into sharded HDF5 (resumable)")
    p.add_argument("pipeline", help="recipe YAML, e.g. pipelines/demo.yaml")
    p.add_argument("--root", help="data root (indexes it first unless --manifest)")
    p.add_argument("--manifest", help="an existing manifest .jsonl (paths relative to --root)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--limit", type=int, help="first N samples only")
    p.add_argument("--shard-size", type=int)
    p.add_argument("--scheduler", help="threads | processes | tcp://HOST:PORT")
    p.add_argument("--cluster", choices=["slurm"], help="start workers with dask-jobqueue")
    p.add_argument("--cluster-config", help="YAML of extra SLURMCluster keywords")
    p.add_argument("--workers", type=int)
    p.add_argument("--device", help="auto | cpu | cuda")
    p.add_argument("--teacher-cache", metavar="DIR",
                   help=f"cache of teacher outputs (teachers.cache; default OUT/{TEACHER_CACHE_DIR}), shared by runs")
    p.add_argument("--overwrite", action="store_true", help="replace outputs made with another config")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--verbose", action="store_true", help=f"dask's log lines on the console too (always in OUT/{LOG_FILE})")
    p.set_defaults(func=_cmd_run)
    v = subparsers.add_parser("verify", help="check a dataset's schema, counts and checksums")
    v.add_argument("out")
    v.add_argument("--deep", action="store_true", help="also decompress every map")
    v.set_defaults(func=_cmd_verify)
    i = subparsers.add_parser("inspect", help="summary table of a dataset")
    i.add_argument("out")
    i.set_defaults(func=_cmd_inspect)
