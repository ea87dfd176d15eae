"""Benchmark ``vcrn simulate --preset paper --every 10``: wall time and peak RSS.

Targets: the three runs, files included, in under 2 minutes on a 2-core machine; peak
RSS under 2 GB. Usage: ``python benchmarks/bench_simulate.py [--every 10] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from vcrn.sim.mission import simulate
from vcrn.sim.scenario import load_preset

TARGET_WALL_S = 120.0
TARGET_RSS_GB = 2.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--every", type=int, default=10)
    parser.add_argument("--water", default=None)
    parser.add_argument("--no-depth", action="store_true")
    parser.add_argument("--keep", type=Path, default=None, help="write here instead of a temp folder")
    args = parser.parse_args()
    scenario = load_preset("paper")
    with tempfile.TemporaryDirectory(prefix="vcrn-bench-") as tmp:
        out = args.keep or Path(tmp) / "SIM"
        start = time.perf_counter()
        summary = simulate(
            scenario,
            out,
            every=args.every,
            water=args.water,
            overwrite=True,
            with_depth=not args.no_depth,
            progress=False,
        )
        wall = time.perf_counter() - start
        size_mb = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / 1e6
    frames = sum(summary.frames.values())
    rss_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(f"paper preset, --every {args.every}: {frames} stereo frames {summary.frames}")
    print(
        f"wall time: {wall:.1f} s ({1000 * wall / frames:.0f} ms per stereo frame, files "
        f"included); target < {TARGET_WALL_S:.0f} s"
    )
    print(f"peak RSS: {rss_gb:.2f} GB; target < {TARGET_RSS_GB:.0f} GB")
    print(f"written: {size_mb:.0f} MB")


if __name__ == "__main__":
    main()
