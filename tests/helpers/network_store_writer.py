"""Sample reference points for the network-store tests, and a writer that kills itself.

``sample_point`` builds a deterministic random PR1/PR2 from a seed. Run as a script,

    python tests/helpers/network_store_writer.py NETWORK N after-point|inside-next-point

it creates ``NETWORK``, stores reference points made from seeds 0, 1, ... and sends itself
SIGKILL at a fixed point of the run: right after the N-th point is stored (``after-point``), or
inside the transaction of point N+1, after all its rows are written and just before its COMMIT
(``inside-next-point``; a tiny page cache makes SQLite spill that transaction's pages into the
file first, so the next open has a real rollback to do).
"""

from __future__ import annotations

import os
import signal
import sys

import cv2
import numpy as np
import shapely

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, make_T
from vcrn.network import (
    FilmingParameters,
    FrameFeatures,
    NetworkStore,
    ReferencePoint,
    Run,
    StereoPairPng,
)

KILL_WRITER_FEATURES = 1500


def random_rigid(rng: np.random.Generator, scale: float = 10.0) -> np.ndarray:
    """A random rigid transform with translation up to ``scale`` metres."""
    return make_T(exp_so3(rng.normal(size=3)), rng.uniform(-scale, scale, 3))


def png_bytes(rng: np.random.Generator) -> bytes:
    """A small random RGB image, PNG-encoded."""
    ok, data = cv2.imencode(".png", rng.integers(0, 256, (12, 16, 3), dtype=np.uint8))
    assert ok
    return data.tobytes()


def sample_point(
    seed: int,
    run_id: int,
    *,
    kind: str = "PR1",
    n_features: int = 100,
    rough: bool = True,
    stereo_pair: bool = False,
) -> ReferencePoint:
    """A random reference point; the same seed gives the same point."""
    rng = np.random.default_rng(seed)
    n = n_features
    features = FrameFeatures(
        keypoints=rng.uniform(0, 1200, (n, 2)).astype(np.float32),
        descriptors=rng.integers(0, 256, (n, 32), dtype=np.uint8),
        points_cam=rng.uniform(-3, 3, (n, 3)).astype(np.float32),
    )
    hull = shapely.MultiPoint(rng.uniform(-2, 2, (12, 2))).convex_hull
    filming = FilmingParameters(
        camera=StereoCamera.from_fov(1200, 900, float(rng.uniform(60, 90)), 0.3),
        altitude_m=float(rng.uniform(1, 4)) if rough else None,
        T_w1_plane=random_rigid(rng, 2.0),
        footprint_xy=np.asarray(hull.exterior.coords)[:-1],
    )
    return ReferencePoint(
        kind=kind,
        run_id=run_id,
        position_index=int(rng.integers(0, 10_000)),
        timestamp=float(rng.uniform(0, 1e4)),
        T_w1_pr=random_rigid(rng, 50.0),
        sigma_m=float(rng.uniform(0, 0.5)),
        rough_position=rng.uniform(-60, 60, 3) if rough else None,
        filming=filming,
        features=features,
        stereo_pair=StereoPairPng(png_bytes(rng), png_bytes(rng)) if stereo_pair else None,
        object_id=f"object-{rng.integers(0, 3)}" if kind == "PR2" else None,
        T_obj_pr=random_rigid(rng, 5.0) if kind == "PR2" else None,
    )


def kill_writer_point(seed: int, run_id: int) -> ReferencePoint:
    """The points the killed writer stores, alternating PR1 and PR2."""
    kind = "PR1" if seed % 2 == 0 else "PR2"
    return sample_point(seed, run_id, kind=kind, n_features=KILL_WRITER_FEATURES)


def _kill_self() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def main(path: str, n: int, mode: str) -> None:
    store = NetworkStore.create(path)
    run_id = store.add_run(Run(name="survey", kind="survey"))
    for seed in range(n):
        store.add_reference_point(kill_writer_point(seed, run_id))
    if mode == "after-point":
        _kill_self()
    elif mode == "inside-next-point":
        store._connection.execute("PRAGMA cache_size = 5")
        store._connection.set_trace_callback(
            lambda statement: _kill_self() if statement == "COMMIT" else None
        )
        store.add_reference_point(kill_writer_point(n, run_id))
    raise SystemExit(f"unknown mode {mode!r} or the kill did not happen")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3])
