"""``vcrn simulate`` end to end: ASL mission layout, read-back, ``--every``, bad input.

Most tests render with a flat-colour fake renderer at a tiny resolution over the real scene;
one renders with the real renderer. Runs are a few seconds long to keep the suite fast.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from vcrn.datasets import open_dataset
from vcrn.datasets.formats import read_asl_groundtruth, read_tum
from vcrn.datasets.sps import load_sps_model
from vcrn.errors import InputError
from vcrn.folders import OutputFolderError
from vcrn.sim.mission import simulate
from vcrn.sim.scenario import CalibrationError, Scenario, ScenarioError, load_scenario
from vcrn.sim.scene import build_scene
from vcrn.sim.trajectory import plan_run

from helpers.sim_fakes import FakeRenderer

SMALL_CAMERA = {"width": 96, "height": 72, "hfov_deg": 70.0, "baseline": 0.25, "fps": 10.0}


@pytest.fixture(scope="module")
def scene():
    return build_scene(0)


def small_scenario(**run_overrides) -> Scenario:
    """Two short runs (~3 s and ~2.4 s) over the protection structure and plain seafloor."""
    survey = {
        "name": "survey",
        "waypoints": [
            {"object": "protection", "offset": [-1.5, 0.0]},
            {"object": "protection", "offset": [0.0, 0.0]},
        ],
        "altitude_m": 3.5,
    }
    survey.update(run_overrides)
    near = {
        "name": "near",
        "waypoints": [[-15.0, 5.0], [-14.0, 5.6]],
        "altitude_m": 4.0,
        "start_time_s": 100.0,
    }
    return Scenario.model_validate({"camera": SMALL_CAMERA, "water": "none", "runs": [survey, near]})


def run_small(scene, out: Path, scenario: Scenario | None = None, **kwargs):
    factory_calls = []

    def renderer_factory(*args, **kw):
        renderer = FakeRenderer(*args, **kw)
        factory_calls.append(renderer)
        return renderer

    summary = simulate(
        scenario or small_scenario(),
        out,
        progress=False,
        scene_factory=lambda seed: scene,
        renderer_factory=renderer_factory,
        **kwargs,
    )
    return summary, factory_calls


def siblings(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir() if p.name != path.name)


def read_sensor_yaml(path: Path) -> dict:
    lines = path.read_text().splitlines()
    assert lines[0] == "%YAML:1.0"
    return yaml.safe_load("\n".join(lines[1:]))


def test_writes_the_asl_mission_layout(scene, tmp_path):
    out = tmp_path / "SIM"
    summary, renderers = run_small(scene, out, every=2)
    assert siblings(out) == []  # the temporary folder was renamed into place
    assert sorted(p.name for p in out.iterdir()) == [
        ".vcrn-output",  # the marker --overwrite looks for
        "near",
        "overview.png",
        "scenario.yaml",
        "sps.yaml",
        "survey",
    ]
    assert load_sps_model(out / "sps.yaml").model_dump() == scene.sps_model.model_dump()
    assert cv2.imread(str(out / "overview.png")) is not None
    assert renderers[0].closed

    mav0 = out / "survey" / "mav0"
    n = summary.frames["survey"]
    stamps = sorted(int(p.stem) for p in (mav0 / "cam0" / "data").iterdir())
    assert len(stamps) == n == len(list((mav0 / "cam1" / "data").iterdir()))
    rows = (mav0 / "cam0" / "data.csv").read_text().splitlines()
    assert rows[0] == "#timestamp [ns],filename"
    assert rows[1:] == [f"{s},{s}.png" for s in stamps]
    assert np.all(np.diff(stamps) == 200_000_000)  # 10 fps, every 2nd frame

    cam0, cam1 = (
        read_sensor_yaml(mav0 / "cam0" / "sensor.yaml"),
        read_sensor_yaml(mav0 / "cam1" / "sensor.yaml"),
    )
    camera = small_scenario().camera.stereo_camera()
    for cam in (cam0, cam1):
        assert cam["sensor_type"] == "camera" and cam["camera_model"] == "pinhole"
        assert cam["rate_hz"] == 5
        assert cam["resolution"] == [96, 72]
        assert cam["intrinsics"] == pytest.approx([camera.fx, camera.fy, camera.cx, camera.cy])
        assert cam["distortion_model"] == "radial-tangential"
        assert cam["distortion_coefficients"] == [0.0, 0.0, 0.0, 0.0]
        assert cam["T_BS"]["cols"] == cam["T_BS"]["rows"] == 4
    np.testing.assert_array_equal(np.reshape(cam0["T_BS"]["data"], (4, 4)), np.eye(4))
    T_body_cam1 = np.eye(4)
    T_body_cam1[0, 3] = 0.25
    np.testing.assert_array_equal(np.reshape(cam1["T_BS"]["data"], (4, 4)), T_body_cam1)

    left = cv2.imread(str(mav0 / "cam0" / "data" / f"{stamps[0]}.png"), cv2.IMREAD_UNCHANGED)
    assert left.shape == (72, 96, 3)
    assert tuple(left[0, 0][::-1]) == (
        0,
        100,
        200,
    )  # RGB (frame_index 0 shade, 100, 200) stored as BGR

    gt_rows = (mav0 / "state_groundtruth_estimate0" / "data.csv").read_text().splitlines()
    assert gt_rows[0].startswith("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w []")
    assert len(gt_rows) == n + 1 and all(len(r.split(",")) == 8 for r in gt_rows[1:])
    tum = read_tum(out / "survey" / "groundtruth.tum")
    asl = read_asl_groundtruth(mav0 / "state_groundtruth_estimate0" / "data.csv")
    np.testing.assert_allclose(tum.timestamps, np.array(stamps) * 1e-9)
    np.testing.assert_allclose(tum.poses, asl.poses, atol=1e-8)

    nav_rows = (mav0 / "nav0" / "data.csv").read_text().splitlines()
    assert nav_rows[0].split(",")[0] == "#timestamp [ns]" and len(nav_rows[0].split(",")) == 9
    nav = np.array([[float(v) for v in r.split(",")] for r in nav_rows[1:]])
    np.testing.assert_array_equal(nav[:, 0].astype(np.int64), stamps)
    truth = asl.positions
    assert np.all(np.linalg.norm(nav[:, 1:3] - truth[:, :2], axis=1) < 4.0)  # noisy, but a fix
    assert np.all(nav[:, 8] > 0)
    nav_sensor = read_sensor_yaml(mav0 / "nav0" / "sensor.yaml")
    T_vehicle_cam = np.reshape(nav_sensor["T_vehicle_cam"]["data"], (4, 4))
    np.testing.assert_allclose(T_vehicle_cam[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    assert nav_sensor["noise"]["bias_tau_s"] == small_scenario().nav.bias_tau_s

    depth = cv2.imread(str(mav0 / "depth0" / "data" / f"{stamps[0]}.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth[0, 0] == 0  # inf -> 0
    assert abs(int(depth[1, 1]) - asl.poses[0, 2, 3] * 1000) <= 1  # fake depth = camera z in mm


def test_calibration_error_films_with_the_true_rig_and_writes_the_nominal_one(scene, tmp_path):
    """The renderer gets the erroneous rig; ``sensor.yaml`` keeps the calibration as written."""
    scenario = small_scenario()
    error = {"focal_scale": 0.005, "baseline_scale": -0.002, "right_rotation_deg": (0.0, 0.02, 0.0)}
    camera = scenario.camera.model_copy(update={"calibration_error": CalibrationError(**error)})
    _, renderers = run_small(scene, tmp_path / "sim", scenario.model_copy(update={"camera": camera}))
    nominal = scenario.camera.stereo_camera()
    filming = renderers[0]
    assert filming.camera.fx == pytest.approx(1.005 * nominal.fx)
    assert filming.camera.cx == nominal.cx
    T = filming.T_left_right
    assert T[:3, 3] == pytest.approx([0.998 * nominal.baseline, 0.0, 0.0])
    assert np.degrees(np.arccos(T[0, 0])) == pytest.approx(0.02) and T[0, 2] > 0  # about y
    cam0 = read_sensor_yaml(tmp_path / "sim" / "survey" / "mav0" / "cam0" / "sensor.yaml")
    assert cam0["intrinsics"] == pytest.approx([nominal.fx, nominal.fy, nominal.cx, nominal.cy])
    cam1 = read_sensor_yaml(tmp_path / "sim" / "survey" / "mav0" / "cam1" / "sensor.yaml")
    assert np.reshape(cam1["T_BS"]["data"], (4, 4))[0, 3] == nominal.baseline


def test_calibration_error_must_be_a_residual():
    with pytest.raises(ValidationError, match="too large for a calibration residual"):
        CalibrationError(right_rotation_deg=(0.0, 2.0, 0.0))


def test_asl_reader_reads_back_camera_and_ground_truth(scene, tmp_path):
    out = tmp_path / "SIM"
    scenario = small_scenario()
    run_small(scene, out, scenario)
    planned = plan_run(scenario.run("near"), scenario.camera, scene, scenario.seed)
    ds = open_dataset(out / "near")
    camera = scenario.camera.stereo_camera()
    assert ds.camera == camera
    assert len(ds) == len(planned)
    np.testing.assert_allclose(ds.timestamps, planned.timestamps, atol=1e-9)
    np.testing.assert_allclose(ds.ground_truth.timestamps, planned.timestamps, atol=1e-9)
    np.testing.assert_allclose(ds.ground_truth.poses, planned.T_sps_cam, atol=1e-6)
    frame = ds[0]
    assert frame.left.shape == (72, 96) and frame.left.dtype == np.uint8


@pytest.mark.slow
def test_every_n_keeps_the_same_frames_fixes_and_noise_seeds(scene, tmp_path):
    scenario = small_scenario()
    _, full_renderers = run_small(scene, tmp_path / "all", scenario, runs=["survey"], with_depth=False)
    _, sub_renderers = run_small(
        scene, tmp_path / "sub", scenario, runs=["survey"], every=3, with_depth=False
    )
    assert not (tmp_path / "sub" / "near").exists()
    assert not (tmp_path / "sub" / "survey" / "mav0" / "depth0").exists()
    assert sub_renderers[0].calls == full_renderers[0].calls[::3]
    for rel in ("mav0/state_groundtruth_estimate0/data.csv", "mav0/nav0/data.csv"):
        full = (tmp_path / "all" / "survey" / rel).read_text().splitlines()
        sub = (tmp_path / "sub" / "survey" / rel).read_text().splitlines()
        assert sub[1:] == full[1:][::3]
    assert read_sensor_yaml(tmp_path / "sub" / "survey" / "mav0" / "cam0" / "sensor.yaml")[
        "rate_hz"
    ] == pytest.approx(10 / 3)


def test_seed_changes_disturbances_and_noise_but_not_the_path(scene):
    scenario = small_scenario()
    a = plan_run(scenario.run("survey"), scenario.camera, scene, seed=0)
    b = plan_run(scenario.run("survey"), scenario.camera, scene, seed=0)
    c = plan_run(scenario.run("survey"), scenario.camera, scene, seed=1)
    np.testing.assert_array_equal(a.T_sps_cam, b.T_sps_cam)
    assert not np.allclose(a.T_sps_cam, c.T_sps_cam)
    assert np.abs(a.T_sps_cam[:, :3, 3] - c.T_sps_cam[:, :3, 3]).max() < 0.5


@pytest.mark.slow
def test_real_renderer_writes_real_images(scene, tmp_path):
    out = tmp_path / "SIM"
    scenario = small_scenario()
    summary = simulate(
        scenario, out, runs=["near"], every=10, progress=False, scene_factory=lambda seed: scene
    )
    assert summary.frames == {"near": 3}
    mav0 = out / "near" / "mav0"
    for stamp_file in sorted((mav0 / "cam0" / "data").iterdir()):
        left = cv2.imread(str(stamp_file))
        right = cv2.imread(str(mav0 / "cam1" / "data" / stamp_file.name))
        depth_mm = cv2.imread(str(mav0 / "depth0" / "data" / stamp_file.name), cv2.IMREAD_UNCHANGED)
        assert left.shape == right.shape == (72, 96, 3)
        assert left.std() > 3.0 and not np.array_equal(left, right)
        assert 3500 < np.median(depth_mm) < 4500  # about 4 m above the seabed


# Bad input: one-line InputError, nothing written.


def assert_nothing_written(out: Path) -> None:
    assert not out.exists()
    assert siblings(out) == []


def test_unknown_scenario_key_is_a_one_line_error(tmp_path):
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump({"runs": [{"name": "a", "waypoints": [[0, 0], [1, 0]], "sped_mps": 1.0}]}))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and "sped_mps" in message
    path.write_text(
        yaml.safe_dump({"runs": [{"name": "a", "waypoints": [[0, 0], {"object": "x", "ofset": [1, 0]}]}]})
    )
    with pytest.raises(ScenarioError, match="ofset"):
        load_scenario(path)


def test_waypoint_outside_the_seafloor_is_refused(scene, tmp_path):
    scenario = small_scenario(waypoints=[[40.0, 0.0], [49.0, 0.0]])
    out = tmp_path / "SIM"
    with pytest.raises(
        ScenarioError, match=r"^small.yaml: run 'survey': waypoint 1 \(49.0, 0.0\) lies outside"
    ) as info:
        run_small(scene, out, scenario, source="small.yaml")
    assert "\n" not in str(info.value)
    assert_nothing_written(out)


def test_camera_under_the_seafloor_is_refused(scene, tmp_path):
    out = tmp_path / "SIM"
    with pytest.raises(ScenarioError, match="under the seafloor"):
        scenario = small_scenario(altitude_m=0.3, object_clearance_m=-5.0, disturbance={"heave_m": 1.0})
        run_small(scene, out, scenario, seed=1)
    assert_nothing_written(out)


def test_camera_inside_an_object_is_refused(scene, tmp_path):
    out = tmp_path / "SIM"
    with pytest.raises(ScenarioError, match="inside an object"):
        run_small(scene, out, small_scenario(altitude_m=1.0, object_clearance_m=-1.0))
    assert_nothing_written(out)


def test_unknown_object_and_run_names_are_refused(scene, tmp_path):
    out = tmp_path / "SIM"
    with pytest.raises(ScenarioError, match="unknown SPS object id 'riser'"):
        run_small(scene, out, small_scenario(waypoints=[{"object": "riser"}, [0.0, 5.0]]))
    with pytest.raises(ScenarioError, match="no run 'far'"):
        run_small(scene, out, runs=["far"])
    assert_nothing_written(out)


def test_non_empty_output_folder_needs_overwrite_and_a_folder_vcrn_wrote(scene, tmp_path):
    out = tmp_path / "SIM"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    with pytest.raises(OutputFolderError, match="exists and is not empty"):
        run_small(scene, out)
    with pytest.raises(OutputFolderError, match="not a folder vcrn wrote"):
        run_small(scene, out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert siblings(out) == []
    (out / "keep.txt").unlink()
    run_small(scene, out)
    (out / "survey" / "groundtruth.tum").write_text("old")
    run_small(scene, out, overwrite=True)  # a simulation of its own: replaced
    assert (out / "survey" / "groundtruth.tum").read_text() != "old"
    assert siblings(out) == []


def test_failure_while_rendering_leaves_nothing_half_written(scene, tmp_path):
    class BrokenRenderer(FakeRenderer):
        def render(self, T_sps_cam, frame_index=0):
            if len(self.calls) == 2:
                raise RuntimeError("GPU lost")
            return super().render(T_sps_cam, frame_index)

    out = tmp_path / "SIM"
    with pytest.raises(RuntimeError, match="GPU lost"):
        simulate(
            small_scenario(),
            out,
            progress=False,
            scene_factory=lambda seed: scene,
            renderer_factory=BrokenRenderer,
        )
    assert_nothing_written(out)


@pytest.mark.slow
def test_cli_reports_bad_input_in_one_line_with_exit_status_2(tmp_path):
    out = tmp_path / "SIM"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    script = "from vcrn.cli.app import main; main()"
    result = subprocess.run(
        [sys.executable, "-c", script, "simulate", "--preset", "paper", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.startswith("vcrn: error:")]
    assert len(lines) == 1 and "exists and is not empty" in lines[0]
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_every_must_be_positive(scene, tmp_path):
    with pytest.raises(InputError, match="--every"):
        run_small(scene, tmp_path / "SIM", every=0)
