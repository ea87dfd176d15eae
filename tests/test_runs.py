"""Survey/inspect from files: outputs, and bad input that must leave the network untouched."""

import json

import numpy as np
import pytest

from vcrn.datasets import open_dataset
from vcrn.datasets.formats import read_tum
from vcrn.errors import InputError
from vcrn.navigation.runner import run_mission
from vcrn.odometry.stereo_odometry import run_odometry, trajectory_of
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence, write_kitti_folder

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out


def mission(folder, width=320, height=240, frames=4):
    seq = WarpedTextureSequence(WarpedTextureConfig(width=width, height=height, frames=frames, altitude=2.5))
    return write_kitti_folder(seq, folder)


@pytest.fixture()
def surveyed(tmp_path):
    network = tmp_path / "net.sqlite"
    summary = run_mission(mission(tmp_path / "survey"), network, None, tmp_path / "res_survey", "survey")
    return tmp_path, network, summary


def test_survey_writes_the_contracted_outputs(surveyed):
    tmp_path, _, summary = surveyed
    res = tmp_path / "res_survey"
    for name in (
        "trajectory_wcs2.tum",
        "trajectory_wcs1.tum",
        "trajectory_sps.tum",
        "trajectory_vo.tum",
        "events.jsonl",
        "summary.json",
    ):
        assert (res / name).is_file(), name
    assert summary["positions"] == 4 and summary["linked"] == "survey"
    assert json.loads((res / "summary.json").read_text())["positions_in_wcs1"] == 4


def test_the_written_vo_chain_is_plain_vo_on_the_same_frames(surveyed):
    """References never feed back into the odometry, so its chain is the plain VO baseline."""
    tmp_path, _, _ = surveyed
    written = read_tum(tmp_path / "res_survey" / "trajectory_vo.tum")
    plain = trajectory_of(list(run_odometry(open_dataset(tmp_path / "survey"))))
    np.testing.assert_allclose(written.timestamps, plain.timestamps)
    np.testing.assert_allclose(written.positions, plain.positions, atol=1e-6)


def test_mission_with_another_camera_is_refused_and_the_network_untouched(surveyed):
    tmp_path, network, _ = surveyed
    before = network.read_bytes()
    other = mission(tmp_path / "other", width=400, height=300)
    with pytest.raises(InputError, match="camera differs"):
        run_mission(other, network, None, tmp_path / "res_other", "inspection")
    assert network.read_bytes() == before
    assert not (tmp_path / "res_other").exists()


def test_existing_result_folder_is_refused(surveyed):
    tmp_path, network, _ = surveyed
    with pytest.raises(InputError, match="not empty"):
        run_mission(tmp_path / "survey", network, None, tmp_path / "res_survey", "inspection")


def test_a_second_survey_is_refused(surveyed):
    tmp_path, network, _ = surveyed
    with pytest.raises(InputError, match="already has a survey"):
        run_mission(tmp_path / "survey", network, None, tmp_path / "res2", "survey")
