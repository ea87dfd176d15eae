"""Accuracy, recall and false recognitions of SPS object recognition on rendered simulator frames.

Frames (all deterministic under --seed), camera 3-5 m above the object's top looking straight
down with a random yaw:

- full: every feature point of the object projects inside both images;
- hidden: about 40 % of the object's feature points fall outside the view (camera shifted);
- negatives: seabed-only views far from the cluster, and views of one object while another is
  asked for; none may be accepted.

An accepted pose more than 10 cm or 2 deg off counts as a wrong recognition: a failure, never
in the "accepted and correct" share (its error still enters the accuracy figures). Prints the
figures the recognition targets name, with wall-clock and CPU time per attempt (the CPU time is
what a shared machine cannot inflate). ``--check`` exits 1 on any wrong accepted result.
Usage:
    python benchmarks/eval_recognition.py [--per-object 12] [--negatives 100] [--water clear]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T, rotation_angle_deg, transform_points
from vcrn.recognition.recognizer import recognize
from vcrn.sim.render import Renderer, make_renderer
from vcrn.sim.scene import Scene, build_scene

CAMERA = StereoCamera.from_fov(1200, 900, 70.0, 0.25)
MARGIN_PX = 8.0
WRONG_POSITION = 0.10  # m: an accepted pose further off is a wrong recognition
WRONG_ROTATION_DEG = 2.0


@dataclass
class Frame:
    left: np.ndarray
    right: np.ndarray


def down_looking(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """``T_sps_cam`` looking straight down, image x along SPS +x turned by ``yaw``."""
    return make_T(exp_so3([0.0, 0.0, yaw]) @ np.diag([1.0, -1.0, -1.0]), [x, y, z])


def in_view_fraction(T_sps_cam: np.ndarray, points_sps: np.ndarray) -> float:
    """Fraction of points projecting inside both images (with a margin)."""
    p = transform_points(inv_T(T_sps_cam), points_sps)
    uv = CAMERA.project(p)
    ur = CAMERA.project(p - [CAMERA.baseline, 0.0, 0.0])[:, 0]
    inside = (
        (p[:, 2] > 0)
        & (uv[:, 0] > MARGIN_PX)
        & (uv[:, 0] < CAMERA.width - MARGIN_PX)
        & (ur > MARGIN_PX)
        & (uv[:, 1] > MARGIN_PX)
        & (uv[:, 1] < CAMERA.height - MARGIN_PX)
    )
    return float(inside.mean())


def sample_view(
    rng: np.random.Generator,
    centre: np.ndarray,
    top_z: float,
    points_sps: np.ndarray,
    lo: float,
    hi: float,
) -> np.ndarray:
    """A down-looking pose 3-5 m above ``top_z`` whose in-view fraction lies in [lo, hi]."""
    for _ in range(2000):
        shift = rng.uniform(-3.0, 3.0, 2) if hi < 1.0 else rng.uniform(-0.5, 0.5, 2)
        T = down_looking(
            centre[0] + shift[0],
            centre[1] + shift[1],
            top_z + rng.uniform(3.0, 5.0),
            rng.uniform(-np.pi, np.pi),
        )
        if lo <= in_view_fraction(T, points_sps) <= hi:
            return T
    raise RuntimeError("no view found with the asked fraction of feature points in view")


@dataclass
class CaseFigures:
    """Outcome of one case: accepted-and-correct count, accepted-but-wrong count, errors."""

    total: int = 0
    correct: int = 0
    wrong: int = 0  # accepted with the camera > 10 cm or > 2 deg off: a failure, never a success
    position_errors: list[float] = field(default_factory=list)
    rotation_errors: list[float] = field(default_factory=list)


@dataclass
class Evaluation:
    """Every figure the targets name."""

    cases: dict[str, CaseFigures]
    negatives: int
    accepted_negatives: int
    wall_ms: list[float]
    cpu_ms: list[float]
    left_out: list[str]


def evaluate(
    per_object: int,
    negatives: int,
    water: str = "clear",
    seed: int = 0,
    scene: Scene | None = None,
    renderer: Renderer | None = None,
) -> Evaluation:
    """Render the evaluation frames (deterministic under ``seed``) and recognise in each.

    ``scene`` and ``renderer`` (built from ``seed`` and ``water`` when not given; a given
    renderer is left open) let a test reuse the ones it already has.
    """
    cv2.setNumThreads(1)
    rng = np.random.default_rng(seed)
    scene = scene or build_scene(seed)
    own_renderer = renderer is None
    renderer = renderer or make_renderer(scene, CAMERA, water=water, seed=seed)
    model = scene.sps_model
    whole = []  # objects that fit entirely in one view
    left_out = []
    for obj in model.objects:
        points_sps = transform_points(obj.T, obj.points)
        top_z = float(points_sps[:, 2].max())
        centre = points_sps.mean(axis=0)
        try:
            sample_view(rng, centre, top_z, points_sps, 1.0, 1.0)
            whole.append((obj, points_sps, top_z, centre))
        except RuntimeError:
            left_out.append(obj.id)
    frame_index = 0
    wall_ms: list[float] = []
    cpu_ms: list[float] = []

    def attempt(T_sps_cam: np.ndarray, objects: list[str] | None):
        nonlocal frame_index
        image = renderer.render(T_sps_cam, frame_index)
        frame_index += 1
        wall, cpu = time.perf_counter(), time.process_time()
        result = recognize(Frame(image.left, image.right), CAMERA, model, objects)
        wall_ms.append(1e3 * (time.perf_counter() - wall))
        cpu_ms.append(1e3 * (time.process_time() - cpu))
        return result

    cases = {}
    for case, lo, hi in (("full", 1.0, 1.0), ("hidden", 0.55, 0.65)):
        figures = CaseFigures()
        for obj, points_sps, top_z, centre in whole:
            for _ in range(per_object):
                T_sps_cam = sample_view(rng, centre, top_z, points_sps, lo, hi)
                result = attempt(T_sps_cam, [obj.id])
                figures.total += 1
                if not result.recognized:
                    continue
                T_obj_cam_true = inv_T(obj.T) @ T_sps_cam
                position = float(np.linalg.norm(result.T_obj_cam[:3, 3] - T_obj_cam_true[:3, 3]))
                rotation = rotation_angle_deg(result.T_obj_cam[:3, :3].T @ T_obj_cam_true[:3, :3])
                figures.position_errors.append(position)
                figures.rotation_errors.append(rotation)
                if position <= WRONG_POSITION and rotation <= WRONG_ROTATION_DEG:
                    figures.correct += 1
                else:
                    figures.wrong += 1
        cases[case] = figures
    done = accepted_negatives = 0
    xmin, xmax, ymin, ymax = scene.extent
    while done < negatives:
        if done % 2 == 0:  # seabed only, away from the cluster
            x, y = rng.uniform(xmin + 8, xmax - 8), rng.uniform(ymin + 5, ymax - 5)
            if np.hypot(x, y) < 25:
                continue
            z = float(scene.surface_height(np.array([x]), np.array([y]))[0])
            T_sps_cam = down_looking(x, y, z + rng.uniform(3.0, 5.0), rng.uniform(-np.pi, np.pi))
            asked = None
        else:  # one object in view, another asked for
            obj, points_sps, top_z, centre = whole[rng.integers(len(whole))]
            T_sps_cam = sample_view(rng, centre, top_z, points_sps, 1.0, 1.0)
            others = [o.id for o in model.objects if o.id != obj.id]
            asked = [others[rng.integers(len(others))]]
        result = attempt(T_sps_cam, asked)
        done += 1
        accepted_negatives += int(result.recognized)
    if own_renderer:
        renderer.close()
    return Evaluation(cases, done, accepted_negatives, wall_ms, cpu_ms, left_out)


def report(evaluation: Evaluation) -> None:
    """Print the figures in the targets' terms."""
    for object_id in evaluation.left_out:
        print(f"{object_id}: never fully in one view at 3-5 m, left out of the accuracy figures")
    for case, label in (
        ("full", "object fully in view"),
        ("hidden", "about 40 % of its points out of view"),
    ):
        figures = evaluation.cases[case]
        share = figures.correct / max(figures.total, 1)
        print(f"{label}: {figures.total} frames, accepted and correct {figures.correct} "
              f"({share:.0%}), accepted but wrong {figures.wrong}")  # fmt: skip
        if figures.position_errors:
            p = 100 * np.asarray(figures.position_errors)
            print(f"  camera position error in the object frame: median {np.median(p):.1f} cm, "
                  f"95th percentile {np.percentile(p, 95):.1f} cm, max {p.max():.1f} cm; "
                  f"rotation error median {np.median(figures.rotation_errors):.2f} deg")  # fmt: skip
    print(f"negative frames (no object, or another object than asked): {evaluation.negatives}, "
          f"accepted {evaluation.accepted_negatives}")  # fmt: skip
    wall, cpu = np.asarray(evaluation.wall_ms), np.asarray(evaluation.cpu_ms)
    print(f"time per attempt (this machine, 1 OpenCV thread): "
          f"median {np.median(wall):.0f} ms, 90th percentile {np.percentile(wall, 90):.0f} ms "
          f"wall clock; CPU time median {np.median(cpu):.0f} ms, "
          f"90th percentile {np.percentile(cpu, 90):.0f} ms")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-object", type=int, default=12, help="frames per object and case")
    parser.add_argument("--negatives", type=int, default=100)
    parser.add_argument("--water", default="clear")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--check", action="store_true", help="exit 1 on any accepted wrong pose or false recognition"
    )
    args = parser.parse_args()
    evaluation = evaluate(args.per_object, args.negatives, args.water, args.seed)
    report(evaluation)
    failures = evaluation.accepted_negatives + sum(f.wrong for f in evaluation.cases.values())
    if args.check and failures:
        raise SystemExit(f"{failures} wrong recognitions accepted")


if __name__ == "__main__":
    main()
