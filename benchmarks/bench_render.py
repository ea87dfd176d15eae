"""Time per 1200x900 stereo pair: rendering + water model (the GL backend reads each view's
radiance back for the sensor-effects kernel) + the left depth, along a straight pass over the
cluster at 4 m altitude.

    .venv/bin/python benchmarks/bench_render.py [--frames 20] [--step 0.5] [--repeat 1] [--raycast]

``--step`` is the distance between consecutive pairs: 0.5 m is the paper's spacing (a position
every 10 frames at 0.5 m/s), 0.05 m a 10 fps video. The GL backend bakes the seabed albedo of
newly seen ground, so the cost per pair grows with the step.

Prints wall and process-CPU milliseconds per pair for each configuration (llvmpipe and the
sensor-effects kernel run on threads, so CPU time above wall time means they used more than one core).
``--repeat N`` times each configuration N times, each with a fresh renderer (an empty atlas), and
adds the median over the runs: a shared machine's speed changes from one run to the next. Beside
each configuration, the median of a fixed job run after every pair (``machine.reference_ms``, ORB
on a fixed image) says how fast the machine ran meanwhile, so figures from different runs can be
compared.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from machine import describe, reference_ms

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import make_T
from vcrn.sim.render import make_renderer
from vcrn.sim.scene import build_scene


def poses(scene, n: int, step: float = 0.5) -> list[np.ndarray]:
    """Camera poses looking down, 4 m above what lies beneath, ``step`` apart along a line through
    the cluster centre (heading 4.8 deg off the x axis)."""
    R = np.diag([1.0, -1.0, -1.0])
    s = step * (np.arange(n) - (n - 1) / 2)
    xs = s * np.cos(np.radians(4.8))
    ys = s * np.sin(np.radians(4.8))
    z = scene.surface_height(xs, ys) + 4.0
    return [make_T(R, (x, y, zz)) for x, y, zz in zip(xs, ys, z, strict=True)]


def time_pairs(renderer, path: list[np.ndarray]) -> tuple[float, float, float]:
    """Median wall and mean CPU milliseconds per stereo pair (after one warm-up render), and the
    median of the machine's reference job (``machine.reference_ms``) run after each pair."""
    renderer.render(path[0], 0)
    walls, cpu, references = [], 0.0, []
    for k, T in enumerate(path):
        t0, c0 = time.perf_counter(), time.process_time()
        renderer.render(T, k)
        walls.append(time.perf_counter() - t0)
        cpu += time.process_time() - c0
        references.append(reference_ms())
    return 1000 * float(np.median(walls)), 1000 * cpu / len(path), float(np.median(references))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--step", type=float, default=0.5, help="metres between pairs")
    parser.add_argument("--repeat", type=int, default=1, help="runs per configuration")
    parser.add_argument("--raycast", action="store_true", help="also time the ray-cast fallback (slow)")
    args = parser.parse_args()
    print(f"machine: {describe()}")
    t0 = time.perf_counter()
    scene = build_scene(0)
    print(f"build_scene: {1000 * (time.perf_counter() - t0):.0f} ms")
    camera = StereoCamera.from_fov(1200, 900, 70.0, 0.25)
    path = poses(scene, args.frames, args.step)
    configs = [
        ("gl", "coastal", True),
        ("gl", "coastal", False),
        ("gl", "none", True),
        ("gl", "turbid", True),
    ]
    if args.raycast:
        configs.append(("raycast", "coastal", False))
    named = False
    for backend, water, antialias in configs:
        walls = []
        for _ in range(max(args.repeat, 1)):
            t0 = time.perf_counter()
            renderer = make_renderer(scene, camera, water=water, backend=backend, antialias=antialias)
            setup = 1000 * (time.perf_counter() - t0)
            if backend == "gl" and not named:
                print(f"GL renderer: {renderer.ctx.info['GL_RENDERER']}")
                named = True
            frames = path if backend == "gl" else path[:3]
            wall, cpu, reference = time_pairs(renderer, frames)
            renderer.close()
            walls.append(wall)
            print(
                f"{backend:8s} water={water:8s} antialias={antialias!s:5s} setup {setup:6.0f} ms   "
                f"per stereo pair: {wall:6.1f} ms wall (median), {cpu:6.1f} ms CPU (mean); "
                f"machine reference {reference:5.1f} ms"
            )
        if len(walls) > 1:
            print(f"{'':8s} median over {len(walls)} runs: {np.median(walls):6.1f} ms wall per pair")


if __name__ == "__main__":
    main()
