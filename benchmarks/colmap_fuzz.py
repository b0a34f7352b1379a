"""Fuzz `labelgen index colmap` with damaged .bin files: random byte changes, cuts, insertions, and 32-bit
fields set to 0, 5 or 2^32-1, in one of the model's five files at a time (run by hand, not in the suite).
Every outcome must be an index (overlaps <= 1) or one LabelgenError within 3 s; anything else is printed.

  python benchmarks/colmap_fuzz.py [--seed 0] [--trials 400]
"""
from __future__ import annotations

import argparse
import collections
import random
import signal
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # the tests' model builder

from labelgen.errors import LabelgenError
from labelgen.io.colmap import index_colmap
from tests.io.test_colmap import build_model, write_scene

FILES = ("rigs", "cameras", "frames", "images", "points3D")
LIMIT_S = 20


class TooSlow(Exception):
    pass


def mutate(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    data, op = bytearray(data), rng.choice(["flip", "flip", "cut", "insert", "u32"])
    if op == "flip":
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
    elif op == "cut":
        data = data[:rng.randrange(len(data))]
    elif op == "insert":
        at = rng.randrange(len(data))
        data[at:at] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
    else:
        at = rng.randrange(max(1, len(data) - 4))
        data[at:at + 4] = rng.choice([b"\xff\xff\xff\xff", b"\x00\x00\x00\x00", b"\x05\x00\x00\x00"])
    return op, bytes(data)


def trial(root: Path) -> str | None:
    """None when the index gave a LabelgenError or pairs with overlaps <= 1; else what went wrong."""
    start = time.perf_counter()
    signal.alarm(LIMIT_S)
    try:
        result = index_colmap(root)
        if any(overlap > 1 for _, _, overlap in result.pairs):
            return "an overlap above 1"
    except LabelgenError:
        pass
    except TooSlow:
        return f"still running after {LIMIT_S} s"
    except Exception as err:  # noqa: BLE001 - what the fuzz looks for
        return repr(err)[:200]
    finally:
        signal.alarm(0)
    seconds = time.perf_counter() - start
    return f"took {seconds:.1f} s" if seconds > 3 else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trials", type=int, default=400)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="labelgen-colmap-fuzz-") as tmp:
        fuzz(write_scene(Path(tmp) / "scene", build_model()), args)


def fuzz(root: Path, args) -> None:
    """--trials random damages of the model's files under root, each restored after its trial; prints the outcomes."""
    originals = {name: (root / "sparse" / f"{name}.bin").read_bytes() for name in FILES}
    rng, outcomes, bad = random.Random(args.seed), collections.Counter(), []

    def too_slow(*_):
        raise TooSlow()
    signal.signal(signal.SIGALRM, too_slow)
    for k in range(args.trials):
        name = rng.choice(FILES)
        op, data = mutate(originals[name], rng)
        (root / "sparse" / f"{name}.bin").write_bytes(data)
        wrong = trial(root)
        outcomes["bad" if wrong else "fine"] += 1
        if wrong:
            bad.append(f"trial {k}: {op} in {name}.bin: {wrong}")
        (root / "sparse" / f"{name}.bin").write_bytes(originals[name])
    print(dict(outcomes))
    print("\n".join(bad))


if __name__ == "__main__":
    main()
