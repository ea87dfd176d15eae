"""Stereo VO speed: median ms per processed position at step 1, single thread, frames decoded
beforehand; beside it the floor (OpenCV ORB-2000 detectAndCompute on both images) and the ratio.

    .venv/bin/python benchmarks/bench_odometry.py [--frames N]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from vcrn.datasets import StereoDataset, open_dataset
from vcrn.odometry import StereoOdometry
from vcrn.synthetic import WarpedTextureConfig, WarpedTextureSequence

KITTI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti-odometry-06-0000-0050"


def bench(name: str, dataset: StereoDataset, frames: int) -> None:
    n = min(frames, len(dataset))
    t0 = time.perf_counter()
    pairs = [dataset[i] for i in range(n)]
    decode_ms = (time.perf_counter() - t0) * 1000 / n
    orb = cv2.ORB_create(nfeatures=2000)
    floor = []
    for f in pairs:
        t = time.perf_counter()
        orb.detectAndCompute(f.left, None)
        orb.detectAndCompute(f.right, None)
        floor.append((time.perf_counter() - t) * 1000)
    vo = StereoOdometry(dataset.camera)
    total = []
    for f in pairs:
        t = time.perf_counter()
        vo.process(f.index, f.timestamp, f.left, f.right)
        total.append((time.perf_counter() - t) * 1000)
    vo_ms, floor_ms = float(np.median(total[1:])), float(np.median(floor))
    print(
        f"{name}: {n} positions {dataset.camera.width}x{dataset.camera.height}, "
        f"decode {decode_ms:.1f} ms/pair (not counted), VO median {vo_ms:.1f} ms/position, "
        f"floor ORB-2000 x2 {floor_ms:.1f} ms, ratio {vo_ms / floor_ms:.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=40)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if KITTI.is_dir():
        bench("KITTI 06 excerpt", open_dataset(KITTI), args.frames)
    else:
        print(f"KITTI excerpt not found at {KITTI}: skipped")
    bench(
        "warped gravel texture", WarpedTextureSequence(WarpedTextureConfig(frames=args.frames)), args.frames
    )


if __name__ == "__main__":
    main()
