"""Benchmark of the network store at scale: 100 000 reference points in the index, the navigator's
candidate search per position, and the bytes a PR1 takes with its real payload.

    python benchmarks/bench_network_store.py [--points 100000] [--real-points 20]
        [--fill-features 8] [--queries 1000] [--dataset FOLDER]

Two kinds of points go into one network:

- Real-size PR1s (``--real-points``): stereo frames 1 m apart (the navigator's PR1 spacing) run
  through the front end with its shipped defaults; each PR1 stores the stereo-matched features
  (keypoint, ORB descriptor, 3D point), its footprint from those points, no images, exactly as
  the navigator builds it. The frames are the package's synthetic gravel seabed seen by the paper
  preset's camera (1200x900, 70 deg, 0.25 m baseline) from 3 m, a texture rich enough to reach the
  front end's feature cap (an upper bound), or the frames of ``--dataset`` (e.g. the KITTI excerpt).
  They are stored as the navigator stores them (one transaction each, synchronous=FULL); the
  benchmark prints their feature counts, array bytes and the file growth per PR1.
- Fill points up to ``--points`` in all, spread over a 200 m x 300 m x 10 m site. 100 000 real
  payloads would make a ~10 GB file, so the fill points carry only ``--fill-features`` features
  each (small payloads); their rows in ``reference_points`` and both R*Trees are the same as a
  real point's, so the index is the one 100 000 real points would have. The fill is written with
  SQLite's syncing and on-disk journal off (``synchronous=OFF``, ``journal_mode=MEMORY``: 100 000
  fsyncs take half an hour here); the file is reopened with the store's durable settings after.

Measured on the filled network: the WCS1 box query alone (the navigator's neighbourhood, 1.5 m
grown by 3 sigma), and the candidate search per position, which is the navigator's own
``Navigator._candidates``: box query, the summaries of the points found (kind, sigma, footprint:
no feature payload), footprint overlap, ranking. It is timed over random positions of the site and
along the real PR1s. The navigator reads a candidate's payload only when it tries a registration
with it (part of the reference attempt's cost); that read is timed on its own ("read one real
PR1"). The file goes to a temporary folder and is deleted.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from vcrn.core.camera import StereoCamera, ground_footprint
from vcrn.core.geometry import make_T, transform_points
from vcrn.datasets import open_dataset
from vcrn.navigation.config import Config, NavigatorConfig
from vcrn.navigation.navigator import Anchor, Navigator
from vcrn.network import FilmingParameters, FrameFeatures, NetworkStore, ReferencePoint, Run
from vcrn.odometry.frontend import StereoFrontend
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence

SITE_M = np.array([200.0, 300.0, 10.0])
ALTITUDE_M = 3.0
PAPER_CAMERA = WarpedTextureConfig(width=1200, height=900, hfov_deg=70.0, baseline=0.25, altitude=ALTITUDE_M)
PR1_SPACING_M = 1.0
SIGMA_M = 0.05
PAYLOAD_TARGET_BYTES = 64 * 1024
SEARCH_TARGET_MS = 1.0
# WCS1 of the benchmark site: z down (as a down-looking survey camera's), the synthetic seabed
# (world z up, ground at z = 0) placed at the site's centre
T_W1_WORLD = make_T(np.diag([1.0, -1.0, -1.0]), [SITE_M[0] / 2, SITE_M[1] / 2, SITE_M[2] / 2])


def real_frames(n: int, dataset: Path | None):
    """``n`` stereo frames about 1 m apart with their camera and ground-truth ``T_w1_cam``."""
    if dataset is not None:
        ds = open_dataset(dataset)
        step = max(1, len(ds) // n)
        indices = list(range(0, len(ds), step))[:n]
        T_w1_cam = [T_W1_WORLD @ ds.ground_truth.poses[i] for i in indices]
        return ds.camera, [ds[i] for i in indices], T_w1_cam
    R = np.diag([1.0, -1.0, -1.0])  # looking down
    poses = np.stack([make_T(R, [k * PR1_SPACING_M, 0.0, ALTITUDE_M]) for k in range(n)])
    seq = WarpedTextureSequence(PAPER_CAMERA, poses)
    return seq.camera, list(seq), [T_W1_WORLD @ T for T in poses]


def real_point(frontend, camera, frame, T_w1_cam, run_id: int) -> ReferencePoint:
    """A PR1 as the navigator forms it: stereo-matched features and their footprint, no images."""
    feats = frontend.process(frame.left, frame.right)
    ok = feats.has_depth
    features = FrameFeatures(feats.keypoints[ok], feats.descriptors[ok], feats.points_cam[ok])
    T_w1_plane, footprint_xy = ground_footprint(transform_points(T_w1_cam, features.points_cam))
    features = features.thinned(NavigatorConfig().point_max_features)  # what the navigator keeps
    return ReferencePoint(
        kind="PR1",
        run_id=run_id,
        position_index=frame.index,
        timestamp=float(frame.timestamp),
        T_w1_pr=T_w1_cam,
        sigma_m=SIGMA_M,
        rough_position=T_w1_cam[:3, 3].copy(),
        filming=FilmingParameters(camera, ALTITUDE_M, T_w1_plane, footprint_xy),
        features=features,
    )


def yaw_rotation(yaw: float) -> np.ndarray:
    """A down-looking camera's rotation in WCS1 (z down) turned by ``yaw`` about the vertical."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def fill_point(rng, run_id: int, index: int, camera: StereoCamera, features: FrameFeatures) -> ReferencePoint:
    """A point at a random place and heading of the site, with a small payload and the footprint
    of a down-looking camera at ``ALTITUDE_M`` (a rectangle on the plane below it)."""
    position = rng.uniform(0, 1, 3) * SITE_M
    R = yaw_rotation(rng.uniform(-np.pi, np.pi))
    half = ALTITUDE_M * np.array([camera.width / camera.fx, camera.height / camera.fy]) / 2
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    T_w1_plane = make_T(R, position + R @ [0.0, 0.0, ALTITUDE_M])
    return ReferencePoint(
        kind="PR1",
        run_id=run_id,
        position_index=index,
        timestamp=float(index),
        T_w1_pr=make_T(R, position),
        sigma_m=SIGMA_M,
        rough_position=position + rng.normal(size=3),
        filming=FilmingParameters(camera, ALTITUDE_M, T_w1_plane, corners),
        features=features,
    )


def search_positions(rng, n: int) -> list[np.ndarray]:
    """Random down-looking camera poses ``T_w1_cam`` over the site."""
    return [make_T(yaw_rotation(rng.uniform(-np.pi, np.pi)), rng.uniform(0, 1, 3) * SITE_M) for _ in range(n)]


def time_candidate_search(navigator: Navigator, poses, features) -> tuple[list[float], list[int]]:
    """Seconds per ``Navigator._candidates`` call at each pose, and the candidates it returned."""
    seconds, found = [], []
    for T_w1_cam in poses:
        navigator.w1 = Anchor(0, T_w1_cam, np.eye(4), SIGMA_M, 0.0)
        t0 = time.perf_counter()
        candidates = navigator._candidates(10**9, np.eye(4), features, None)
        seconds.append(time.perf_counter() - t0)
        found.append(len(candidates))
    return seconds, found


def stats_ms(seconds: list[float]) -> str:
    ms = np.asarray(seconds) * 1e3
    return f"median {np.median(ms):.3f} ms, p95 {np.percentile(ms, 95):.3f} ms, mean {ms.mean():.3f} ms"


def verdict(value: float, target: float) -> str:
    return "met" if value <= target else "NOT met"


def store_real_points(store: NetworkStore, run_id: int, camera, frames, T_w1_cams) -> list[ReferencePoint]:
    """Store the real-payload PR1s as the navigator does; print their size and insert time."""
    frontend = StereoFrontend(camera)
    real, insert_s, growth = [], [], []
    for frame, T_w1_cam in zip(frames, T_w1_cams, strict=True):
        point = real_point(frontend, camera, frame, T_w1_cam, run_id)
        size = store.path.stat().st_size
        t0 = time.perf_counter()
        point_id = store.add_reference_point(point)
        insert_s.append(time.perf_counter() - t0)
        growth.append(store.path.stat().st_size - size)
        real.append(dataclasses.replace(point, id=point_id))
    n_features = [len(p.features) for p in real]
    arrays = [
        sum(a.nbytes for a in (p.features.keypoints, p.features.descriptors, p.features.points_cam))
        + p.filming.footprint_xy.nbytes
        for p in real
    ]
    per_point = sum(growth) / len(growth)
    print(
        f"  stereo-matched features per PR1: median {statistics.median(n_features):.0f} "
        f"(min {min(n_features)}, max {max(n_features)}); 52 bytes each "
        "(keypoint 8, descriptor 32, 3D point 12)"
    )
    print(
        f"  stored arrays per PR1 (features + footprint): median {statistics.median(arrays) / 1024:.1f} KiB, "
        f"max {max(arrays) / 1024:.1f} KiB; file growth per PR1 {per_point / 1024:.1f} KiB; target <= "
        f"{PAYLOAD_TARGET_BYTES / 1024:.0f} KiB: {verdict(max(per_point, *arrays), PAYLOAD_TARGET_BYTES)}"
    )
    print(
        "  insert per PR1 (one transaction, synchronous=FULL): "
        f"median {statistics.median(insert_s) * 1e3:.1f} ms"
    )
    return real


def fill(store: NetworkStore, run_id: int, n: int, camera, n_features: int, rng) -> None:
    """Fill the index with ``n`` small-payload points (durability off: see the module docstring)."""
    features = FrameFeatures(
        keypoints=rng.uniform(0, camera.width, (n_features, 2)).astype(np.float32),
        descriptors=rng.integers(0, 256, (n_features, 32), dtype=np.uint8),
        points_cam=rng.uniform(-2, 2, (n_features, 3)).astype(np.float32),
    )
    store._connection.execute("PRAGMA synchronous = OFF")
    store._connection.execute("PRAGMA journal_mode = MEMORY")
    t0 = time.perf_counter()
    for index in range(n):
        store.add_reference_point(fill_point(rng, run_id, index, camera, features))
    print(
        f"fill: {n} points with {n_features} features each (small payloads, scale test only), "
        f"{time.perf_counter() - t0:.0f} s with synchronous=OFF"
    )


def measure_search(path: Path, camera, real: list[ReferencePoint], n_queries: int, rng) -> None:
    """Open, box queries, point reads and the navigator's candidate search; print the figures."""
    open_ms = []
    for verify in (True, False):
        t0 = time.perf_counter()
        with NetworkStore.open(path, readonly=True, verify=verify):
            open_ms.append((time.perf_counter() - t0) * 1e3)
    print(
        f"file {path.stat().st_size / 2**20:.0f} MiB; "
        f"open: {open_ms[0]:.0f} ms with verify, {open_ms[1]:.1f} ms without"
    )
    config = NavigatorConfig()
    half = config.neighbourhood_m + 3 * SIGMA_M
    poses = search_positions(rng, n_queries)
    with NetworkStore.open(path, verify=False) as store:  # writable: the navigator adds its run
        query_s, in_box = [], []
        for T_w1_cam in poses:
            lo, hi = T_w1_cam[:3, 3] - half, T_w1_cam[:3, 3] + half
            t0 = time.perf_counter()
            in_box.append(len(store.query_w1_box(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])))
            query_s.append(time.perf_counter() - t0)
        read_s = []
        for point in real:
            t0 = time.perf_counter()
            store.get_reference_point(point.id)
            read_s.append(time.perf_counter() - t0)
        navigator = Navigator(store, camera, None, "search", "inspection", None, Config(navigator=config))
        searches = {
            "over the site": time_candidate_search(navigator, poses, real[0].features),
            "beside the real PR1s": time_candidate_search(  # 0.36 m from each
                navigator, [p.T_w1_pr @ make_T(t=[0.3, 0.2, 0.0]) for p in real], real[0].features
            ),
        }
    print(f"read one real PR1 (with its payload): median {statistics.median(read_s) * 1e3:.3f} ms")
    target = f"target median <= {SEARCH_TARGET_MS:.0f} ms"
    print(
        f"WCS1 box query ({2 * half:.1f} m cube, the navigator's neighbourhood): {stats_ms(query_s)}; "
        f"{np.mean(in_box):.1f} points in the box on average; "
        f"{target}: {verdict(np.median(query_s) * 1e3, SEARCH_TARGET_MS)}"
    )
    for where, (seconds, kept) in searches.items():
        print(
            f"candidate search per position {where} (Navigator._candidates: query, summaries, "
            f"footprint overlap, rank): {stats_ms(seconds)}; {np.mean(kept):.1f} candidates kept; "
            f"{target}: {verdict(np.median(seconds) * 1e3, SEARCH_TARGET_MS)}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=100_000, help="points in the index, all kinds")
    parser.add_argument("--real-points", type=int, default=20, help="PR1s with their real payload")
    parser.add_argument("--fill-features", type=int, default=8, help="features of each fill point")
    parser.add_argument("--queries", type=int, default=1000, help="search positions over the site")
    parser.add_argument("--dataset", type=Path, help="real-payload frames from this folder instead")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    camera, frames, T_w1_cams = real_frames(args.real_points, args.dataset)
    n_fill = max(0, args.points - len(frames))
    source = args.dataset or (
        f"synthetic gravel seabed, {camera.width}x{camera.height} paper-preset camera at {ALTITUDE_M:.0f} m"
    )
    print(f"network store: {len(frames) + n_fill} points in the index; search at {args.queries} positions")
    print(f"real-payload PR1s: {len(frames)} from {source}, front end defaults, images excluded")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.vcrn"
        with NetworkStore.create(path) as store:
            survey = store.add_run(Run(name="survey", kind="survey"))
            real = store_real_points(store, survey, camera, frames, T_w1_cams)
            fill(store, survey, n_fill, camera, args.fill_features, rng)
        measure_search(path, camera, real, args.queries, rng)


if __name__ == "__main__":
    main()
