"""Stereo VO speed: median ms per processed position at step 1, single thread, frames decoded
beforehand; beside it the floor (OpenCV ORB-2000 detectAndCompute on both images) and the ratio.

Each figure is given as process CPU time and as wall time: on a shared machine the wall time
carries the other processes' load, the CPU time much less. The first position (it only starts
the map) is left out, and the numba kernels are compiled (or loaded from their cache) before
timing starts.

    .venv/bin/python benchmarks/bench_odometry.py [--frames N] [--mission SIM/survey]

``--mission`` adds a simulated run (an ASL folder written by ``vcrn simulate``, e.g. the paper
preset's survey: 1200x900 underwater images) beside the warped-texture pairs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np
from machine import describe

from vcrn.datasets import StereoDataset, StereoFrame, open_dataset
from vcrn.odometry.stereo_odometry import StereoOdometry
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence

KITTI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti-odometry-06-0000-0050"


def floor(orb: cv2.ORB, frame: StereoFrame) -> None:
    """The floor's work for one pair: ORB-2000 ``detectAndCompute`` on both images."""
    orb.detectAndCompute(frame.left, None)
    orb.detectAndCompute(frame.right, None)


def warm_up(dataset: StereoDataset, frames: list[StereoFrame]) -> None:
    """Compile or load the numba kernels (the first two positions reach all of them)."""
    vo = StereoOdometry(dataset.camera)
    for f in frames[:2]:
        vo.process(f.index, f.timestamp, f.left, f.right)


def bench(name: str, dataset: StereoDataset, frames: int) -> None:
    n = min(frames, len(dataset))
    t0 = time.perf_counter()
    pairs = [dataset[i] for i in range(n)]
    decode_ms = (time.perf_counter() - t0) * 1000 / n
    orb = cv2.ORB_create(nfeatures=2000)
    warm_up(dataset, pairs)
    vo = StereoOdometry(dataset.camera)
    floor_cpu, floor_wall, vo_cpu, vo_wall = [], [], [], []
    # the floor and the VO alternate pair by pair, so that both see the machine at the same speed
    for f in pairs:
        t, c = time.perf_counter(), time.process_time()
        floor(orb, f)
        floor_wall.append((time.perf_counter() - t) * 1000)
        floor_cpu.append((time.process_time() - c) * 1000)
        t, c = time.perf_counter(), time.process_time()
        vo.process(f.index, f.timestamp, f.left, f.right)
        vo_wall.append((time.perf_counter() - t) * 1000)
        vo_cpu.append((time.process_time() - c) * 1000)
    size = f"{dataset.camera.width}x{dataset.camera.height}"
    print(f"{name}: {n} positions {size}, decode {decode_ms:.1f} ms/pair (not counted)")
    for kind, vo_ms, floor_ms in (("CPU", vo_cpu, floor_cpu), ("wall", vo_wall, floor_wall)):
        vo_median, floor_median = float(np.median(vo_ms[1:])), float(np.median(floor_ms))
        print(
            f"  {kind:4s}: VO median {vo_median:.1f} ms/position, floor ORB-2000 x2 {floor_median:.1f} ms, "
            f"ratio {vo_median / floor_median:.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--mission", type=Path, help="also time this ASL mission folder")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    print(f"machine: {describe()}")
    if KITTI.is_dir():
        bench("KITTI 06 excerpt", open_dataset(KITTI), args.frames)
    else:
        print(f"KITTI excerpt not found at {KITTI}: skipped")
    bench(
        "warped gravel texture", WarpedTextureSequence(WarpedTextureConfig(frames=args.frames)), args.frames
    )
    if args.mission is not None:
        bench(f"mission {args.mission}", open_dataset(args.mission), args.frames)


if __name__ == "__main__":
    main()
