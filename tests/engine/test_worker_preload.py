import subprocess
import sys


def _in_a_fresh_process(code: str, tmp_path) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          cwd=tmp_path).stdout.strip()


def test_the_preload_leaves_collection_on_and_what_it_loaded_frozen(tmp_path):
    code = ("import gc, cv2; import labelgen.engine.worker_preload; "
            "print(gc.isenabled(), gc.get_freeze_count() > 10000, cv2.getNumThreads())")
    assert _in_a_fresh_process(code, tmp_path) == "True True 1"

