"""Where plain VO goes wrong on a run with ground truth: the error of every step's relative motion.

For each processed position: the error of the odometry's step ``T_prev_cur`` against the true
step (translation in cm, rotation in degrees), the map matches and pose inliers, the share of
keypoints with a stereo depth, and how far the inliers spread across the image (10th-90th
percentile of their columns and rows). A step far off with hundreds of inliers in a narrow strip
is an ill-conditioned pose, not a lack of matches. Ground truth is read for the comparison only;
the odometry never sees it.

    .venv/bin/python benchmarks/vo_step_errors.py MISSION [--first N] [--last M] [--worst K]

MISSION is any folder with ground truth that ``vcrn odometry`` reads, e.g. ``SIM/far`` written by
``vcrn simulate --preset paper --every 10``. Steps before ``--first`` run but are not printed;
``--worst`` also lists the K steps with the largest translation error.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vcrn.core.geometry import inv_T, rotation_angle_deg
from vcrn.datasets import open_dataset
from vcrn.odometry.stereo_odometry import OdometryStep, StereoOdometry


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mission", type=Path)
    parser.add_argument("--first", type=int, default=0, help="first position to print")
    parser.add_argument("--last", type=int, default=None, help="last position to process")
    parser.add_argument("--worst", type=int, default=5, help="list this many worst steps")
    args = parser.parse_args()
    dataset = open_dataset(args.mission)
    if dataset.ground_truth is None:
        raise SystemExit(f"{args.mission}: no ground truth to compare with")
    last = len(dataset) - 1 if args.last is None else min(args.last, len(dataset) - 1)
    vo = StereoOdometry(dataset.camera)
    rows = []
    T_true_prev = None
    print("pos  status  matches inliers depth  step err cm  rot err deg  inlier cols     inlier rows")
    for i in range(last + 1):
        frame = dataset[i]
        step = vo.process(frame.index, frame.timestamp, frame.left, frame.right)
        T_true = dataset.ground_truth.interpolate(np.array([frame.timestamp]), max_gap=1e-3).poses[0]
        if T_true_prev is not None:
            E = inv_T(inv_T(T_true_prev) @ T_true) @ step.T_prev_cur
            err_cm, err_deg = 100 * float(np.linalg.norm(E[:3, 3])), rotation_angle_deg(E[:3, :3])
            rows.append((i, err_cm, err_deg))
            if i >= args.first:
                depth = float(step.features.has_depth.mean()) if len(step.features) else 0.0
                print(
                    f"{i:3d}  {step.status:6s}  {step.matches:7d} {step.inliers:7d} {depth:5.2f}"
                    f"  {err_cm:11.2f}  {err_deg:11.3f}  {spread(step, 0):14s}  {spread(step, 1)}"
                )
        T_true_prev = T_true
    errors = np.array([r[1] for r in rows])
    print(f"steps {len(rows)}: translation error median {np.median(errors):.2f} cm, max {errors.max():.2f}")
    for i, err_cm, err_deg in sorted(rows, key=lambda r: -r[1])[: args.worst]:
        print(f"  worst: position {i}: {err_cm:.2f} cm, {err_deg:.3f} deg")


def spread(step: OdometryStep, axis: int) -> str:
    """10th-90th percentile of the pose inliers' image coordinate (``axis`` 0: column, 1: row)."""
    if len(step.inlier_features) == 0:
        return "-"
    lo, hi = np.percentile(step.features.keypoints[step.inlier_features, axis], [10, 90])
    return f"{lo:4.0f}-{hi:4.0f} px"


if __name__ == "__main__":
    main()
