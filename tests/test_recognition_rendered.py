"""Recognition on rendered simulator frames with ground truth: accuracy, no false recognitions.

The last test runs the evaluation script's own frame sampler and scoring
(``benchmarks/eval_recognition.py``) on a few frames of each of its cases; the full set is run by
``python benchmarks/eval_recognition.py --check``.
"""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T, rotation_angle_deg
from vcrn.recognition.recognizer import recognize
from vcrn.sim.render import make_renderer
from vcrn.sim.scene import build_scene

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out

CAMERA = StereoCamera.from_fov(1200, 900, 70.0, 0.25)
EVAL_SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "eval_recognition.py"


def load_eval_script():
    spec = importlib.util.spec_from_file_location("eval_recognition", EVAL_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@dataclass
class Frame:
    left: np.ndarray
    right: np.ndarray


@pytest.fixture(scope="module")
def sim():
    scene = build_scene(0)
    renderer = make_renderer(scene, CAMERA, water="clear", seed=0)  # as the evaluation renders
    yield scene, renderer
    renderer.close()


def above(obj, altitude: float, yaw: float, offset=(0.0, 0.0)) -> np.ndarray:
    """``T_sps_cam`` looking straight down, ``altitude`` above the object's highest point."""
    top = float((obj.T[:3, :3] @ obj.points.T)[2].max() + obj.T[2, 3])
    R = exp_so3([0.0, 0.0, yaw]) @ np.diag([1.0, -1.0, -1.0])
    return make_T(R, [obj.T[0, 3] + offset[0], obj.T[1, 3] + offset[1], top + altitude])


def assert_recognised_pose(result, obj, T_sps_cam: np.ndarray, max_m: float, max_deg: float) -> None:
    """``result`` recognised ``obj`` with the camera pose in its frame within ``max_m`` / ``max_deg``."""
    assert result.recognized, result.reason
    assert result.object_id == obj.id
    T_obj_cam_true = inv_T(obj.T) @ T_sps_cam
    assert np.linalg.norm(result.T_obj_cam[:3, 3] - T_obj_cam_true[:3, 3]) < max_m
    assert rotation_angle_deg(result.T_obj_cam[:3, :3].T @ T_obj_cam_true[:3, :3]) < max_deg


@pytest.mark.parametrize(
    ("altitude", "yaw", "offset"),
    [(3.2, 0.3, (0.2, -0.1)), (4.8, -1.4, (0.1, 0.3))],
)
def test_manifold_pose_in_object_frame_from_rendered_pair(sim, altitude, yaw, offset) -> None:
    scene, renderer = sim
    manifold = scene.sps_model.get("manifold")
    T_sps_cam = above(manifold, altitude, yaw, offset)
    image = renderer.render(T_sps_cam)
    result = recognize(Frame(image.left, image.right), CAMERA, scene.sps_model)
    assert_recognised_pose(result, manifold, T_sps_cam, 0.03, 0.5)
    assert result.matched >= 8


def test_manifold_recognised_from_a_half_size_pair() -> None:
    """A 600x450 camera in coastal water (``vcrn demo --quick``): corners are detected at the same
    working width as at 1200x900, so the pixel-sized parameters keep their meaning (detected at
    half of 600 px, only 2 corners stood above the seabed here)."""
    scene = build_scene(0)
    camera = StereoCamera.from_fov(600, 450, 70.0, 0.25)
    renderer = make_renderer(scene, camera, water="coastal", seed=0)
    manifold = scene.sps_model.get("manifold")
    T_sps_cam = above(manifold, 4.0, 1.0, (0.0, 0.2))
    image = renderer.render(T_sps_cam)
    renderer.close()
    result = recognize(Frame(image.left, image.right), camera, scene.sps_model)
    assert_recognised_pose(result, manifold, T_sps_cam, 0.06, 1.0)


def test_no_wrong_pose_accepted_on_evaluation_frames(sim) -> None:
    """Seabed-only frames, frames of another object than asked, and accepted poses of the asked
    object more than 10 cm or 2 deg off: none of them may be accepted."""
    scene, renderer = sim
    evaluation = load_eval_script().evaluate(1, 4, scene=scene, renderer=renderer)
    assert evaluation.accepted_negatives == 0, "false recognition on a negative frame"
    for case, figures in evaluation.cases.items():
        assert figures.wrong == 0, f"{case}: accepted pose off by more than 10 cm or 2 deg"
        assert figures.total >= 3
    assert evaluation.cases["full"].correct >= 1
