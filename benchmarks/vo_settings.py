"""Compare odometry settings by accuracy and by speed, as the README's FAST-threshold table does.

For each setting: the KITTI 06 excerpt's ATE (SE(3)-aligned) and mean relative translation error
over 10-pose segments; the RMS error of every step's relative motion over the simulated runs; the
median ms per position on the simulated survey and its ratio to the floor (OpenCV ORB-2000 on both
images), all settings and the floor timed alternately position by position (a shared machine's
speed drifts, so only figures taken side by side compare). Ground truth is read for the
comparison only.

    .venv/bin/python benchmarks/vo_settings.py SIM ["frontend.fast_threshold=16" ...]

SIM is a folder written by ``vcrn simulate --preset paper --every 10`` (its survey, near and far
runs). Each further argument is one setting: space-separated ``field=value`` pairs of
``OdometryConfig`` (``frontend.field`` for ``FrontendConfig``); the defaults always come first.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np
from bench_odometry import KITTI, floor, warm_up

from vcrn.datasets import StereoDataset, open_dataset
from vcrn.evaluation import metrics
from vcrn.odometry.frontend import FrontendConfig
from vcrn.odometry.stereo_odometry import OdometryConfig, StereoOdometry, run_odometry, trajectory_of

RUNS = ("survey", "near", "far")


def parse_setting(text: str) -> OdometryConfig:
    """``OdometryConfig`` from ``"field=value frontend.field=value ..."`` (each value of its
    field's type)."""
    changes: dict[str, dict[str, object]] = {"odometry": {}, "frontend": {}}
    for pair in text.split():
        name, _, value = pair.partition("=")
        part, field = ("frontend", name.removeprefix("frontend.")) if "." in name else ("odometry", name)
        defaults = FrontendConfig() if part == "frontend" else OdometryConfig()
        if not value or field not in {f.name for f in dataclasses.fields(defaults)}:
            raise SystemExit(f"not a setting: {pair!r} (field=value of OdometryConfig or frontend.*)")
        changes[part][field] = type(getattr(defaults, field))(value)
    return OdometryConfig(frontend=FrontendConfig(**changes["frontend"]), **changes["odometry"])


def errors_against_truth(dataset: StereoDataset, config: OdometryConfig):
    """The estimate and the ground truth (first camera's frame), associated, and the failures."""
    steps = list(run_odometry(dataset, config))
    est, gt = metrics.associate(trajectory_of(steps), dataset.ground_truth_in_first_camera())
    return est, gt, sum(s.status == "failed" for s in steps)


def timed(dataset: StereoDataset, configs: list[OdometryConfig], positions: int) -> np.ndarray:
    """Median CPU ms per position of each setting, then of the floor, timed in rotating order."""
    frames = [dataset[i] for i in range(min(positions, len(dataset)))]
    orb = cv2.ORB_create(nfeatures=2000)
    runs = [StereoOdometry(dataset.camera, c) for c in configs]
    jobs = [lambda f, vo=vo: vo.process(f.index, f.timestamp, f.left, f.right) for vo in runs]
    jobs.append(lambda f: floor(orb, f))
    warm_up(dataset, frames)
    ms = np.zeros((len(frames), len(jobs)))
    for i, frame in enumerate(frames):
        for j in np.roll(np.arange(len(jobs)), -i):
            t = time.process_time()
            jobs[j](frame)
            ms[i, j] = 1000 * (time.process_time() - t)
    return np.median(ms[1:], axis=0)  # the first position only starts the map


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sim", type=Path, help="folder with the simulated survey, near and far runs")
    parser.add_argument("settings", nargs="*", help='e.g. "frontend.fast_threshold=16 klt_levels=1"')
    parser.add_argument("--positions", type=int, default=50, help="survey positions timed")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    names = ["defaults", *args.settings]
    configs = [OdometryConfig(), *(parse_setting(s) for s in args.settings)]
    runs = {run: open_dataset(args.sim / run) for run in RUNS}
    kitti = open_dataset(KITTI) if KITTI.is_dir() else None
    speed = timed(runs["survey"], configs, args.positions)
    print(f"{'setting':40s}     ms /floor  step RMS failed  KITTI ATE, RPE")
    for name, config, ms in zip(names, configs, speed, strict=False):
        step_errors, failed = [], 0
        for dataset in runs.values():
            est, gt, fails = errors_against_truth(dataset, config)
            step_errors.append(metrics.rpe_translation(est, gt, 1))
            failed += fails
        rms = 100 * float(np.sqrt(np.mean(np.square(np.concatenate(step_errors)))))
        kitti_figures = "KITTI excerpt not found"
        if kitti is not None:
            est, gt, _ = errors_against_truth(kitti, config)
            ate = 100 * metrics.ape(est, gt).rmse
            rpe = metrics.relative_translation_error_percent(est, gt, 10)
            kitti_figures = f"{ate:6.3f}cm {rpe:6.4f}%"
        print(f"{name:40s} {ms:6.1f} {ms / speed[-1]:6.3f} {rms:7.4f}cm {failed:6d} {kitti_figures}")
    print(f"floor (ORB-2000 on both survey images): {speed[-1]:.1f} ms")


if __name__ == "__main__":
    main()
