"""The malloc settings of a worker with CPU forwards (engine/worker_memory.py): a thread that allocates and frees
the same large blocks over and over (a teacher's forward) gets them again without page faults, free memory goes
back to the OS at the end of each shard task, and a run's workers with a CPU teacher have the settings while
those without keep glibc's. Each check runs in a fresh process: the settings are for the whole process."""
import os
import statistics
import subprocess
import sys
import textwrap

import pytest
import yaml

from labelgen.cli import main
from labelgen.process_memory import glibc

pytestmark = pytest.mark.skipif(glibc() is None, reason="the settings are glibc's")

# faults of the later rounds of allocating, touching and freeing a 48 MiB block (over glibc's largest mmap
# threshold) and eight 6 MiB ones (a forward's activations) in a new thread
ROUNDS = '''
import resource, threading
import numpy as np

def faults():
    return resource.getrusage(resource.RUSAGE_THREAD).ru_minflt

def rounds(out):
    for k in range(4):
        start = faults()
        blocks = [np.ones(48 * 2**20 // 8)] + [np.ones(6 * 2**20 // 8) for _ in range(8)]
        del blocks
        if k:
            out.append(faults() - start)

def later_rounds():
    out = []
    thread = threading.Thread(target=rounds, args=(out,))
    thread.start()
    thread.join()
    return out
'''


def run_python(code: str) -> str:
    """stdout of code run by a fresh interpreter with glibc's defaults (dask's nannies export their workers'
    settings into the process that starts them: an earlier run in this one may have left some)."""
    env = {key: value for key, value in os.environ.items() if not key.startswith("MALLOC_")}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=120, check=False, env=env)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_a_tuned_process_gives_a_thread_its_large_blocks_again_without_page_faults():
    default = eval(run_python(ROUNDS + "print(later_rounds())"))
    tuned = eval(run_python("from labelgen.engine.worker_memory import tune_malloc\nassert tune_malloc()\n"
                            + ROUNDS + "print(later_rounds())"))
    assert max(tuned) <= 8, tuned                     # a few pages of the thread's own, not the blocks
    assert min(default) > 8 * max(max(tuned), 1), (default, tuned)   # glibc's defaults map them in every round


def test_free_memory_goes_back_to_the_os_when_a_shard_task_ends():
    rss = run_python('''
        import numpy as np
        from labelgen.engine.worker_memory import tune_malloc
        from labelgen.process_memory import releasing_free_memory

        def rss_mib():
            return int(open("/proc/self/statm").read().split()[1]) * 4096 // 2**20

        tune_malloc()
        with releasing_free_memory():
            blocks = [np.ones(2**20) for _ in range(40)]   # 320 MiB, freed below: kept by the heap
            del blocks
            kept = rss_mib()
        print(kept, rss_mib())
    ''')
    kept, after = map(int, rss.split())
    assert kept - after > 250, (kept, after)


PROBE = ROUNDS + '''

class Rounds:
    """A user normals teacher that makes the allocation rounds in its own forward (the teacher thread)."""
    def __init__(self, config, checkpoint, device):
        pass

    def predict(self, images):
        with open(LOG, "a") as out:
            out.write(repr(later_rounds()) + "\\n")
        return [{"normals": np.tile(np.float32([0, 0, -1]), (*image.shape[:2], 1))} for image in images]
'''


@pytest.mark.parametrize(("scheduler", "workers"), [("processes", 2), ("threads", 1)])
def test_a_teachers_forwards_on_the_runs_workers_take_no_page_faults(demo_tree, tmp_path, monkeypatch, scheduler,
                                                                     workers):
    """Forked from the tuned fork server (processes) or in the run's own process, tuned before the cluster's
    threads start (threads: run in a fresh process, as the settings are the process's; one worker thread, as
    the end of another thread's shard hands back the pages this one just freed)."""
    root, manifest = demo_tree
    log = tmp_path / "rounds.log"
    (tmp_path / "rounds_probe_mod.py").write_text(f"LOG = {str(log)!r}\n" + PROBE)
    recipe = tmp_path / "recipe.yaml"
    recipe.write_text(yaml.safe_dump({
        "input": {"kind": "manifest"}, "output": {"shard_size": 2}, "keypoints": {"enabled": False},
        "teachers": {"normals": {"model": "rounds_probe_mod:Rounds", "batch_size": 1}},
        "engine": {"scheduler": scheduler, "workers": workers}}))
    args = ["run", str(recipe), "--root", str(root), "--manifest", str(manifest), "--out", str(tmp_path / "out"),
            "--no-progress"]
    if scheduler == "threads":
        run_python(f"import sys\nsys.path.insert(0, {str(tmp_path)!r})\nfrom labelgen.cli import main\n"
                   f"assert main({args!r}) == 0")
    else:
        monkeypatch.syspath_prepend(str(tmp_path))   # the workers get the parent's sys.path
        try:
            assert main(args) == 0
        finally:
            sys.modules.pop("rounds_probe_mod", None)
    rounds = [eval(line) for line in log.read_text().splitlines()]
    # most take none (glibc's defaults fault in every one); the shard's other threads may grow the heap meanwhile
    assert len(rounds) == 6 and statistics.median(n for r in rounds for n in r) <= 8, rounds


def test_a_dask_spawned_worker_is_tuned_when_it_joins_a_run_with_cpu_forwards_and_only_then():
    """dask's nanny exports MALLOC_TRIM_THRESHOLD_=65536 to the workers it spawns (an external cluster's, a SLURM
    job's): WorkerSetup sets the settings at run time where the worker runs teacher forwards on its CPU; without
    teachers (the label and keypoint path) it leaves glibc's."""
    found = run_python(ROUNDS + textwrap.dedent('''
        from distributed import Client, LocalCluster
        from labelgen.engine.worker_setup import WorkerSetup

        class CpuForwards(WorkerSetup):
            def forwards_on_cpu(self, worker_name):
                return True

        def main_thread_rounds():
            out = []
            rounds(out)
            return out

        if __name__ == "__main__":
            with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \\
                    Client(cluster) as client:
                found = []
                for setup in (WorkerSetup(keypoints=False), CpuForwards(keypoints=False)):
                    client.register_plugin(setup)
                    found.append(list(client.run(main_thread_rounds).values())[0])
                print(found)
    '''))
    untouched, tuned = eval(found)
    assert max(tuned) <= 8 and min(untouched) > 8 * max(max(tuned), 1), (untouched, tuned)
