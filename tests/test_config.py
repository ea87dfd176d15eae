"""The configuration: every key reachable from a file and from --set, checked, written into each
result and read back to the same run."""

import subprocess
import sys

import pytest

from vcrn.config import ConfigError, config_keys, dump_config
from vcrn.datasets.formats import read_tum
from vcrn.navigation.config import CONFIG_FILE, Config, load_config
from vcrn.navigation.runner import run_mission
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence, write_kitti_folder

VCRN = [sys.executable, "-m", "vcrn"]


def test_the_dump_reads_back_to_the_defaults_and_gives_every_key_a_meaning(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(dump_config(Config()))
    assert load_config(path) == Config()
    keys = config_keys(Config())
    for section in ("navigator.", "odometry.", "odometry.frontend.", "registration.", "recognition.corners."):
        assert any(k.startswith(section) for k in keys), section
    assert [k for k, (_, meaning) in keys.items() if not meaning] == []


def test_a_file_then_settings_in_order(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(
        "odometry:\n  min_inliers: 30\n  frontend:\n    fast_threshold: 16\nnavigator:\n  near_start_m: 5\n"
    )
    config = load_config(path, ["odometry.min_inliers=40", "registration.match_ratio=0.8"])
    assert config.odometry.min_inliers == 40  # the setting comes after the file
    assert config.odometry.frontend.fast_threshold == 16
    assert config.navigator.near_start_m == 5.0 and isinstance(config.navigator.near_start_m, float)
    assert config.registration.match_ratio == 0.8
    assert config.recognition == Config().recognition
    # YAML 1.1 reads 1e6 (no dot) as a string; a number is meant
    assert load_config(None, ["odometry.bearing_sigma_px=1e6"]).odometry.bearing_sigma_px == 1e6


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "odometry:\n  min_inlier: 30\n",
            "unknown key odometry.min_inlier (did you mean odometry.min_inliers?)",
        ),
        ("odometry:\n  min_inliers: many\n", "odometry.min_inliers: input should be a valid integer"),
        ("odometry:\n  min_inliers: 0\n", "odometry.min_inliers: input should be greater than or equal to 1"),
        (
            "registration:\n  match_ratio: 1.5\n",
            "registration.match_ratio: input should be less than or equal",
        ),
        ("odometry:\n  frontend: 3\n", "odometry.frontend is a section of keys, not a value"),
        ("navigator:\n  only_gainful_references: 1\n", "navigator.only_gainful_references"),
        ("- a list\n", "a configuration is a mapping of keys"),
        ("odometry: [unclosed\n", "not valid YAML"),
    ],
)
def test_a_bad_file_is_one_error_naming_the_file_and_the_key(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    line = str(caught.value)
    assert line.startswith(f"{path}: ") and message in line and "\n" not in line


def test_a_bad_setting_names_the_setting():
    with pytest.raises(ConfigError, match=r"^--set odometry\.nope=1: unknown key odometry\.nope$"):
        load_config(None, ["odometry.nope=1"])
    with pytest.raises(ConfigError, match="expected key=value"):
        load_config(None, ["odometry.min_inliers"])


@pytest.mark.slow
def test_the_cli_refuses_a_bad_key_in_one_line(tmp_path):
    done = subprocess.run(
        [*VCRN, "config", "dump", "--set", "navigator.drift=2"], capture_output=True, text=True
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "vcrn: error: --set navigator.drift=2: unknown key navigator.drift"
        " (did you mean navigator.drift_per_m?)"
    ]


@pytest.mark.slow
def test_a_result_folder_holds_the_configuration_that_reproduces_it(tmp_path):
    seq = WarpedTextureSequence(WarpedTextureConfig(width=320, height=240, frames=4, altitude=2.5))
    mission = write_kitti_folder(seq, tmp_path / "mission")
    changed = load_config(None, ["odometry.frontend.n_features=800", "navigator.pr1_spacing_m=0.3"])
    run_mission(mission, tmp_path / "a.sqlite", None, tmp_path / "a", "survey", config=changed)
    written = load_config(tmp_path / "a" / CONFIG_FILE)
    assert written == changed
    run_mission(mission, tmp_path / "b.sqlite", None, tmp_path / "b", "survey", config=written)
    for name in ("trajectory_wcs1.tum", "trajectory_vo.tum"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()
    default = tmp_path / "default"
    run_mission(mission, tmp_path / "c.sqlite", None, default, "survey")
    assert (
        read_tum(default / "trajectory_vo.tum").positions.tolist()
        != read_tum(tmp_path / "a" / "trajectory_vo.tum").positions.tolist()
    )  # the setting did reach the odometry


@pytest.mark.slow
def test_odometry_writes_its_configuration_beside_the_trajectory(tmp_path):
    seq = WarpedTextureSequence(WarpedTextureConfig(width=320, height=240, frames=3, altitude=2.5))
    write_kitti_folder(seq, tmp_path / "seq")
    out = tmp_path / "traj.tum"
    args = [*VCRN, "odometry", str(tmp_path / "seq"), "--out", str(out), "--set", "odometry.min_inliers=25"]
    done = subprocess.run(args, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert load_config(tmp_path / "traj.config.yaml").odometry.min_inliers == 25
