"""Per-pair pose error of recoverPose's two distance thresholds on a scene of distant points: LoFTR's call as
written (its positional 1e9 lands in the 50-baseline overload) against labelgen's (distanceThresh=1e9).

    python benchmarks/pose_cheirality.py [--pairs 8] [--near 60] [--far 400] [--noise 0.2]
"""
from __future__ import annotations

import argparse

import numpy as np

from labelgen.eval.estimators import opencv_relative_pose
from labelgen.eval.metrics import pose_error_deg
from labelgen.testing.eval_scenes import look_at

K = np.array([[288.0, 0, 159.5], [0, 288, 119.5], [0, 0, 1]])


def project(pose: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = (K @ (pose[:3, :3] @ X.T + pose[:3, 3:])).T
    return x[:, :2] / x[:, 2:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--near", type=float, default=60.0, help="nearest point, baselines")
    parser.add_argument("--far", type=float, default=400.0, help="farthest point, baselines")
    parser.add_argument("--noise", type=float, default=0.2, help="keypoint noise, px")
    args = parser.parse_args()
    print("pair  error@50 (LoFTR's call)  error@1e9 (labelgen)")
    for seed in range(args.pairs):
        rng = np.random.default_rng(seed)
        z = rng.uniform(args.near, args.far, 300)
        X = np.c_[rng.uniform(-0.4, 0.4, (300, 2)) * z[:, None], z]
        pose = look_at(np.array([1.0, 0.1, 0.0]), np.array([0.0, 0.0, (args.near + args.far) / 2]), roll_deg=2)
        p0 = project(np.eye(4), X) + rng.normal(0, args.noise, (300, 2))
        p1 = project(pose, X) + rng.normal(0, args.noise, (300, 2))
        cells = []
        for distance in (50.0, 1e9):
            estimate = opencv_relative_pose(p0, p1, K, K, 0.5, distance)
            cells.append("no pose" if estimate is None else f"{pose_error_deg(pose, estimate.R, estimate.t)[0]:.2f}")
        print(f"{seed:4d}  {cells[0]:>23}  {cells[1]:>20}")


if __name__ == "__main__":
    main()
