"""Benchmark of the network store: inserts with a real-size payload, box queries, reads, open.

    python benchmarks/bench_network_store.py [--points 10000] [--features 1000] [--queries 1000]

Stores ``--points`` reference points (PR1, each with ``--features`` stereo-matched features:
keypoint, ORB descriptor, 3D point; no stereo pair) spread over a 200 m x 300 m site, one
transaction each as the navigator does, then runs ``--queries`` WCS1 box queries the size of a
referencing neighbourhood (4 m x 4 m x 4 m) and reads back the points they find. Prints the time
per insert, per query and per read, the file size and the bytes per point, and the time to open
(with and without the structural check). The file goes to a temporary folder and is deleted.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from vcrn.camera import StereoCamera
from vcrn.geometry import exp_so3, make_T
from vcrn.network import FilmingParameters, FrameFeatures, NetworkStore, ReferencePoint, Run

SITE_M = np.array([200.0, 300.0, 10.0])
NEIGHBOURHOOD_HALF_M = 2.0


def random_point(rng: np.random.Generator, run_id: int, index: int, n: int) -> ReferencePoint:
    """A PR1 at a random place of the site with ``n`` random features."""
    camera = StereoCamera.from_fov(1200, 900, 80.0, 0.3)
    position = rng.uniform(0, 1, 3) * SITE_M
    footprint = np.array([[-1.5, -1.1], [1.5, -1.1], [1.5, 1.1], [-1.5, 1.1]]) + position[:2]
    return ReferencePoint(
        kind="PR1",
        run_id=run_id,
        position_index=index,
        timestamp=index * 1.0,
        T_w1_pr=make_T(exp_so3(rng.normal(size=3) * 0.1), position),
        sigma_m=0.05,
        rough_position=position + rng.normal(size=3),
        filming=FilmingParameters(camera, 2.0, np.eye(4), footprint),
        features=FrameFeatures(
            keypoints=rng.uniform(0, 1200, (n, 2)).astype(np.float32),
            descriptors=rng.integers(0, 256, (n, 32), dtype=np.uint8),
            points_cam=rng.uniform(-2, 2, (n, 3)).astype(np.float32),
        ),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--features", type=int, default=1000)
    parser.add_argument("--queries", type=int, default=1000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.vcrn"
        insert_s = []
        with NetworkStore.create(path) as store:
            run_id = store.add_run(Run(name="survey", kind="survey"))
            for index in range(args.points):
                point = random_point(rng, run_id, index, args.features)
                t0 = time.perf_counter()
                store.add_reference_point(point)
                insert_s.append(time.perf_counter() - t0)
        size = path.stat().st_size

        timings = {}
        for verify in (True, False):
            t0 = time.perf_counter()
            store = NetworkStore.open(path, readonly=True, verify=verify)
            timings[verify] = time.perf_counter() - t0
            if verify:
                store.close()

        centres = rng.uniform(0, 1, (args.queries, 3)) * SITE_M
        query_s, found = [], []
        for centre in centres:
            lo, hi = centre - NEIGHBOURHOOD_HALF_M, centre + NEIGHBOURHOOD_HALF_M
            t0 = time.perf_counter()
            ids = store.query_w1_box(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
            query_s.append(time.perf_counter() - t0)
            found.extend(ids)
        read_s = []
        for point_id in found[:1000]:
            t0 = time.perf_counter()
            store.get_reference_point(point_id)
            read_s.append(time.perf_counter() - t0)
        store.close()

    ms = 1e3
    print(f"network store: {args.points} points x {args.features} features, {args.queries} queries")
    print(
        f"insert per point: median {statistics.median(insert_s) * ms:.2f} ms, "
        f"mean {statistics.mean(insert_s) * ms:.2f} ms (one transaction each, synchronous=FULL)"
    )
    print(
        f"WCS1 box query ({2 * NEIGHBOURHOOD_HALF_M:.0f} m cube): median "
        f"{statistics.median(query_s) * ms:.3f} ms, mean {statistics.mean(query_s) * ms:.3f} ms, "
        f"{len(found) / args.queries:.2f} points found per query"
    )
    if read_s:
        print(f"read one point: median {statistics.median(read_s) * ms:.3f} ms")
    print(f"file size: {size / 2**20:.1f} MiB, {size / args.points / 1024:.1f} KiB per point")
    print(f"open: {timings[True] * ms:.0f} ms with verify, {timings[False] * ms:.1f} ms without")


if __name__ == "__main__":
    main()
