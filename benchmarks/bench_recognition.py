"""Speed of one recognition attempt on a 1200x900 stereo pair, single thread.

Renders one simulator frame over the manifold (3.5 m above its top) and one over bare seabed,
then times, over --repeats runs each: the corner front end alone (Harris on both images, row
matching, triangulation), a full attempt for the one object asked for, and a full attempt against
every object of the SPS model. Corner detection and triangulation are included in every attempt.

    python benchmarks/bench_recognition.py [--repeats 20]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from vcrn.core.camera import StereoCamera  # noqa: E402
from vcrn.core.geometry import make_T  # noqa: E402
from vcrn.core.image import to_gray  # noqa: E402
from vcrn.recognition.corners import stereo_cloud  # noqa: E402
from vcrn.recognition.recognizer import recognize  # noqa: E402
from vcrn.sim.render import make_renderer  # noqa: E402
from vcrn.sim.scene import build_scene  # noqa: E402


@dataclass
class Frame:
    left: np.ndarray
    right: np.ndarray


def timed(fn, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and CPU milliseconds of ``repeats`` calls (CPU time: what a shared machine's
    other jobs cannot inflate)."""
    fn()  # warm caches (model signatures, OpenCV buffers)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1e3 * np.asarray(wall), 1e3 * np.asarray(cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    camera = StereoCamera.from_fov(1200, 900, 70.0, 0.25)
    scene = build_scene(0)
    renderer = make_renderer(scene, camera, water="clear", seed=0)
    manifold = scene.sps_model.get("manifold")
    top = float(manifold.T[2, 3] + manifold.points[:, 2].max())
    views = {
        "manifold in view": make_T(
            np.diag([1.0, -1.0, -1.0]), [manifold.T[0, 3], manifold.T[1, 3], top + 3.5]
        ),
        "bare seabed": make_T(np.diag([1.0, -1.0, -1.0]), [-35.0, 20.0, 4.0]),
    }
    for name, T_sps_cam in views.items():
        image = renderer.render(T_sps_cam, 0)
        frame = Frame(to_gray(image.left), to_gray(image.right))
        result = recognize(frame, camera, scene.sps_model)
        print(f"{name}: recognised={result.recognized} object={result.object_id} matched={result.matched}")
        for label, fn in (
            (
                "front end (corners + stereo + triangulation)",
                lambda f=frame: stereo_cloud(f.left, f.right, camera),
            ),
            (
                "attempt, one object asked",
                lambda f=frame: recognize(f, camera, scene.sps_model, ["manifold"]),
            ),
            (
                "attempt, every object of the model",
                lambda f=frame: recognize(f, camera, scene.sps_model),
            ),
        ):
            ms, cpu = timed(fn, args.repeats)
            print(
                f"  {label}: median {np.median(ms):.1f} ms, min {ms.min():.1f} ms, "
                f"max {ms.max():.1f} ms; CPU median {np.median(cpu):.1f} ms"
            )
    renderer.close()


if __name__ == "__main__":
    main()
