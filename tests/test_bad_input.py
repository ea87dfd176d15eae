"""Bad input to the command line: an image list, calibration or scenario that no real rig or
vehicle has ends with one line ``vcrn: error: FILE: problem`` and exit status 2, never with a
traceback, a trajectory of zeros or a simulation that runs until memory is gone, and the input
is left byte for byte as it was.

Every case runs the command line's entry point in this process (``helpers.cli``);
``test_the_command_line_in_process_is_the_real_one`` checks it against ``python -m vcrn``.
"""

from __future__ import annotations

import copy
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, make_T
from vcrn.sim.scenario import load_scenario
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence, write_kitti_folder

from helpers.asl_writer import sensor_yaml, write_asl
from helpers.cli import run_vcrn
from helpers.files import folder_state

Cli = Callable[..., subprocess.CompletedProcess]


@pytest.fixture(scope="module")
def vcrn() -> Cli:
    """``vcrn(*args)``: the command line, run in this process (``helpers.cli``)."""
    return run_vcrn


def expect_refused(result: subprocess.CompletedProcess, where: str | Path, problem: str) -> None:
    """Exit status 2 and exactly one line on stderr, ``vcrn: error: WHERE: ...``, that says ``problem``."""
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and result.stderr.endswith("\n"), result.stderr
    assert lines[0].startswith(f"vcrn: error: {where}:"), lines[0]  # FILE: or FILE:LINE:
    assert problem in lines[0], lines[0]


def refuse_mission(vcrn: Cli, mission: Path, where: str | Path, problem: str) -> None:
    """``vcrn odometry MISSION`` is refused, writes no trajectory and leaves the mission as it was."""
    before = folder_state(mission)
    out = mission.parent / "out.tum"
    expect_refused(vcrn("odometry", mission, "--out", out), where, problem)
    assert not out.exists()
    assert folder_state(mission) == before


# Missions: a small good one of each layout, copied and broken by each test.

SEQUENCE = WarpedTextureConfig(width=64, height=48, frames=3, altitude=1.0)
K = StereoCamera.from_fov(SEQUENCE.width, SEQUENCE.height, SEQUENCE.hfov_deg, SEQUENCE.baseline).K
T_BODY_CAM0 = np.eye(4)
T_BODY_CAM1 = make_T(np.eye(3), [SEQUENCE.baseline, 0.0, 0.0])  # right of cam0: an ideal pair


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> dict[str, Path]:
    """A KITTI folder and an ASL folder of the same three stereo pairs (64x48)."""
    root = tmp_path_factory.mktemp("good")
    seq = WarpedTextureSequence(SEQUENCE)
    frames = list(seq)
    stamps = (1_000_000_000 + np.arange(len(frames)) * 100_000_000).astype(np.int64)
    left, right = [f.left for f in frames], [f.right for f in frames]
    write_asl(root / "asl", stamps, left, right, T_BODY_CAM0, T_BODY_CAM1, K)
    return {"kitti": write_kitti_folder(seq, root / "kitti"), "asl": root / "asl"}


@pytest.fixture()
def kitti(good, tmp_path) -> Path:
    return Path(shutil.copytree(good["kitti"], tmp_path / "kitti"))


@pytest.fixture()
def asl(good, tmp_path) -> Path:
    return Path(shutil.copytree(good["asl"], tmp_path / "asl"))


def set_calib(folder: Path, matrix: str, **entries: float) -> None:
    """Replace entries of ``P0``/``P1`` in ``calib.txt``, e.g. ``set_calib(f, "P1", e00=0.0)``."""
    path = folder / "calib.txt"
    lines = path.read_text().splitlines()
    for i, line in enumerate(lines):
        label, _, rest = line.partition(":")
        if label == matrix:
            values = rest.split()
            for key, value in entries.items():
                values[int(key[1]) * 4 + int(key[2])] = repr(float(value))
            lines[i] = f"{label}: {' '.join(values)}"
    path.write_text("\n".join(lines) + "\n")


def write_sensor(folder: Path, cam: str, T_BS: np.ndarray, intrinsics: np.ndarray = K) -> Path:
    """Replace ``camN/sensor.yaml``; returns its path."""
    path = folder / "mav0" / cam / "sensor.yaml"
    path.write_text(sensor_yaml(T_BS, intrinsics, (SEQUENCE.width, SEQUENCE.height)))
    return path


def test_the_good_missions_run(vcrn, kitti, asl, tmp_path):
    for mission in (kitti, asl):
        out = tmp_path / f"{mission.name}.tum"
        result = vcrn("odometry", mission, "--out", out)
        assert result.returncode == 0, result.stderr
        assert len(out.read_text().splitlines()) == SEQUENCE.frames


def test_the_command_line_in_process_is_the_real_one(vcrn, asl):
    (asl / "mav0" / "cam0" / "data.csv").write_bytes(b"\xff\xfe binary\n")
    args = ["odometry", str(asl), "--out", str(asl.parent / "out.tum")]
    real = subprocess.run([sys.executable, "-m", "vcrn", *args], capture_output=True, text=True)
    here = vcrn(*args)
    assert (here.returncode, here.stdout, here.stderr) == (real.returncode, real.stdout, real.stderr)
    assert real.returncode == 2


# 1. mav0/camN/data.csv


@pytest.mark.parametrize(
    ("row", "problem"),
    [
        ("1100000000,../../cam1/data/1100000000.png", "image name '../../cam1/data/1100000000.png' leaves"),
        ("1100000000,data/../../x.png", "image name 'data/../../x.png' leaves the camera's data folder"),
        ("1100000000,ABSOLUTE", "leaves the camera's data folder"),
        ("1000000000,1100000000.png", "timestamp 1000000000 repeats line 2"),
        ("1100000000,", "no image name after timestamp 1100000000"),
    ],
    ids=["dot-dot", "in-and-out", "absolute", "duplicate-stamp", "no-name"],
)
def test_bad_image_list_row(vcrn, asl, row, problem):
    csv = asl / "mav0" / "cam0" / "data.csv"
    # an image that exists: an absolute name or ../ was silently read from another folder
    row = row.replace("ABSOLUTE", str(asl / "mav0" / "cam1" / "data" / "1100000000.png"))
    lines = csv.read_text().splitlines()
    lines[2] = row  # the second image, line 3
    csv.write_text("\n".join(lines) + "\n")
    refuse_mission(vcrn, asl, f"{csv}:3", problem)


@pytest.mark.parametrize("name", ["mav0/cam0/data.csv", "mav0/cam1/sensor.yaml", "calib.txt"])
def test_binary_text_file(vcrn, kitti, asl, name):
    mission = kitti if name == "calib.txt" else asl
    path = mission / name
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    refuse_mission(vcrn, mission, path, "not a text file (invalid start byte at byte 0)")


# 2. sensor.yaml extrinsics


@pytest.mark.parametrize(
    ("T_BS_cam1", "problem"),
    [
        (make_T(np.eye(3), [-0.25, 0.0, 0.0]), "put cam1 0.250 m to the left of cam0, a negative baseline"),
        (np.eye(4), "the two cameras' T_BS give a zero baseline"),
        (make_T(np.eye(3), [0.0, 0.25, 0.0]), "put cam1 at (0.000, 0.250, 0.000) m from cam0, not beside it"),
        (
            make_T(np.eye(3), [0.05, 0.0, 0.25]),
            "put cam1 at (0.050, 0.000, 0.250) m from cam0, not beside it",
        ),
        (make_T(exp_so3([0.0, np.pi / 2, 0.0]), [0.25, 0.0, 0.0]), "turn cam1's optical axis 90.0 deg"),
    ],
    ids=["negative-baseline", "identical-cameras", "above", "in-front", "turned-away"],
)
def test_impossible_stereo_extrinsics(vcrn, asl, T_BS_cam1, problem):
    write_sensor(asl, "cam1", T_BS_cam1)
    refuse_mission(vcrn, asl, asl / "mav0" / "cam0" / "sensor.yaml", problem)


@pytest.mark.parametrize(
    ("cam", "T_BS", "problem"),
    [
        ("cam1", T_BODY_CAM1 @ np.diag([2.0, 1.0, 1.0, 1.0]), "rotation not orthonormal"),
        ("cam0", np.diag([1.0, -1.0, 1.0, 1.0]), "rotation is a mirror"),
        ("cam1", T_BODY_CAM1 + np.diag([0.0, 0.0, 0.0, 1.0]), "last row [0.0, 0.0, 0.0, 2.0]"),
    ],
    ids=["scaled", "mirrored", "projective"],
)
def test_T_BS_that_is_not_rigid(vcrn, asl, cam, T_BS, problem):
    path = write_sensor(asl, cam, T_BS)
    refuse_mission(vcrn, asl, path, f"T_BS is not a rigid transform ({problem}")


# 3. KITTI calib.txt


@pytest.mark.parametrize(
    ("entries", "problem"),
    [
        ({"e00": 0.0}, "P1 focal lengths must be positive, got fx=0,"),
        ({"e00": -45.7, "e03": 11.4}, "P1 focal lengths must be positive, got fx=-45.7,"),
        ({"e11": 0.0}, "P1 focal lengths must be positive, got fx=45.7007, fy=0"),
        ({"e00": float("nan")}, "calib.txt:2: NaN or infinite value in calibration"),
        ({"e00": 1e-320}, "camera parameters must be finite"),
    ],
    ids=["zero-fx", "negative-fx", "zero-fy", "nan-fx", "denormal-fx"],
)
def test_bad_P1(vcrn, kitti, entries, problem):
    set_calib(kitti, "P1", **entries)
    refuse_mission(vcrn, kitti, kitti / "calib.txt", problem)


def test_bad_P0_fy(vcrn, kitti):
    set_calib(kitti, "P0", e11=-1.0)
    refuse_mission(
        vcrn, kitti, kitti / "calib.txt", "P0 focal lengths must be positive, got fx=45.7007, fy=-1"
    )


# 4. a camera that no real rig has: 10-100000 px focal length, 0.005-10 m baseline, 16-20000 px sides


@pytest.mark.parametrize(
    ("focal", "baseline", "problem"),
    [
        (None, 1e-5, "stereo baseline 1e-05 m is outside 0.005-10 m"),
        (None, 20.0, "stereo baseline 20 m is outside 0.005-10 m"),
        (1e300, 0.25, "focal length fx=1e+300 px is outside 10-100000 px"),
        (5.0, 0.25, "focal length fx=5 px is outside 10-100000 px"),
    ],
    ids=["baseline-1e-5", "baseline-20", "focal-1e300", "focal-5"],
)
def test_kitti_camera_out_of_bounds(vcrn, kitti, focal, baseline, problem):
    fx = K[0, 0] if focal is None else focal
    set_calib(kitti, "P0", e00=fx, e11=fx)
    set_calib(kitti, "P1", e00=fx, e11=fx, e03=-fx * baseline)
    refuse_mission(vcrn, kitti, kitti / "calib.txt", problem)


def test_kitti_images_too_small(vcrn, kitti):
    for image in sorted(kitti.glob("image_*/*.png")):
        cv2.imwrite(str(image), np.full((12, 20), 128, np.uint8))
    refuse_mission(vcrn, kitti, kitti / "calib.txt", "image size 20x12 px is outside 16-20000 px a side")


@pytest.mark.parametrize(
    ("focal", "baseline", "problem"),
    [
        (None, 1e-5, "stereo baseline 1e-05 m is outside 0.005-10 m"),
        (1e300, 0.25, "focal length fx=1e+300 px is outside 10-100000 px"),
    ],
    ids=["baseline-1e-5", "focal-1e300"],
)
def test_asl_camera_out_of_bounds(vcrn, asl, focal, baseline, problem):
    intrinsics = K.copy()
    if focal is not None:
        intrinsics[0, 0] = intrinsics[1, 1] = focal
    cam0 = write_sensor(asl, "cam0", T_BODY_CAM0, intrinsics)
    write_sensor(asl, "cam1", make_T(np.eye(3), [baseline, 0.0, 0.0]), intrinsics)
    refuse_mission(vcrn, asl, cam0, problem)


# 5. the scenario file

GOOD_SCENARIO = {
    "water": "none",
    "camera": {"width": 96, "height": 72, "hfov_deg": 70.0, "baseline": 0.25, "fps": 10.0},
    "runs": [{"name": "survey", "waypoints": [[-15.0, 5.0], [-14.0, 5.6]], "altitude_m": 4.0}],
}


def scenario_file(folder: Path, **changes: object) -> Path:
    """GOOD_SCENARIO with ``changes`` (``camera__fps=...``: camera.fps; ``run__...``: the run's)."""
    data = copy.deepcopy(GOOD_SCENARIO)
    for key, value in changes.items():
        where, _, name = key.rpartition("__")
        {"": data, "camera": data["camera"], "run": data["runs"][0]}[where][name] = value
    folder.mkdir(exist_ok=True)
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_good_scenario_loads(tmp_path):
    load_scenario(scenario_file(tmp_path))


@pytest.mark.parametrize(
    ("changes", "problem"),
    [
        ({"run__speed_mps": 1e-9}, "runs.0.speed_mps: 1e-09 m/s is outside 0.05-5 m/s"),
        ({"run__speed_mps": 50.0}, "runs.0.speed_mps: 50 m/s is outside 0.05-5 m/s"),
        ({"run__altitude_m": -1.0}, "runs.0.altitude_m: -1 m is outside 0.3-100 m"),
        ({"run__altitude_m": [4.0, 0.1]}, "runs.0.altitude_m: 0.1 m is outside 0.3-100 m"),
        (
            {"run__waypoints": [[-40.0, 0.0], [40.0, 0.0]] * 4, "run__speed_mps": 0.05, "camera__fps": 100},
            "run 'survey': 560 m at 0.05 m/s and 100 fps is 1,120,001 frames (at most 1,000,000 a run)",
        ),
        ({"camera__fps": 1000}, "camera.fps: 1000 fps is outside 0.1-100 fps"),
        ({"camera__fps": 0.01}, "camera.fps: 0.01 fps is outside 0.1-100 fps"),
        ({"camera__baseline": 1e-5}, "camera.baseline: 1e-05 m is outside 0.005-10 m"),
        ({"camera__width": 8}, "camera.width: 8 px is outside 16-20000 px"),
        ({"camera__height": 100_000}, "camera.height: 100000 px is outside 16-20000 px"),
        (
            {"camera__width": 16, "camera__hfov_deg": 169.0},
            "camera: focal length fx=0.770312 px is outside 10-100000 px (from width 16 and hfov_deg 169)",
        ),
        ({"run__start_time_s": 1e300}, "runs.0.start_time_s: 1e+300 s is outside 0-9e+09 s"),
        ({"seed": -1}, "seed: Input should be greater than or equal to 0"),
        ({"nav": {"bias_sigma_m": float("nan")}}, "nav.bias_sigma_m: Input should be a finite number"),
        ({"run__turn_radius_m": float("inf")}, "runs.0.turn_radius_m: Input should be a finite number"),
    ],
    ids=[
        "crawling",
        "racing",
        "below-seabed",
        "one-waypoint-too-low",
        "million-frames",
        "fps-1000",
        "fps-0.01",
        "baseline-1e-5",
        "width-8",
        "height-100000",
        "focal-below-10px",
        "start-1e300",
        "negative-seed",
        "nan-noise",
        "infinite-turn-radius",
    ],
)
def test_scenario_out_of_bounds(vcrn, tmp_path, changes, problem):
    path = scenario_file(tmp_path / "in", **changes)
    before = folder_state(path.parent)
    out = tmp_path / "SIM"
    expect_refused(vcrn("simulate", path, "--out", out), path, problem)
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["in"]
    assert folder_state(path.parent) == before
