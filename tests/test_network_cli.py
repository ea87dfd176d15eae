"""The network through the command line: ``vcrn network show/plot``, bad input to ``vcrn inspect``
(one error line, exit 2, the network's bytes unchanged) and a real survey killed at its N-th point."""

from __future__ import annotations

import dataclasses
import sqlite3
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from vcrn.cli import app as cli
from vcrn.datasets.sps import SpsModel
from vcrn.navigation.runner import run_mission
from vcrn.network import SCHEMA_VERSION, NetworkStore
from vcrn.network.plot import camera_down, top_view
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence, write_kitti_folder

from helpers.files import file_state, network_copy
from helpers.sim_fakes import FakeScene

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out

SURVEY_FRAMES = 16  # 0.3 m a frame: PR1s about every 1.2 m (the navigator's spacing is 1 m)


def mission(folder: Path, frames: int, width: int = 320, height: int = 240) -> Path:
    """A synthetic KITTI folder: the first ``frames`` positions of the survey's path over its seabed."""
    config = WarpedTextureConfig(width=width, height=height, frames=SURVEY_FRAMES, altitude=2.5, speed=3.0)
    site = WarpedTextureSequence(config)
    sequence = WarpedTextureSequence(config, site.ground_truth.poses[:frames])
    sequence._texture, sequence._origin = site._texture, site._origin  # one seabed for all missions
    return write_kitti_folder(sequence, folder)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> dict[str, Path]:
    """A surveyed network (PR1s, one PR2 of object 'manifold'), an inspection linked to it, missions
    and SPS models; tests work on copies of the network."""
    root = tmp_path_factory.mktemp("site")
    paths = {
        "survey": mission(root / "survey", SURVEY_FRAMES),
        "inspection": mission(root / "inspection", 3),
        "again": mission(root / "again", 2),
        "other_camera": mission(root / "other_camera", 2, width=400, height=300),
        "network": root / "site.vcrn",
        "sps": root / "sps.yaml",
        "sps_without_manifold": root / "sps_other.yaml",
    }
    run_mission(paths["survey"], paths["network"], None, root / "res_survey", "survey")
    model = FakeScene().sps_model
    model.save(paths["sps"])
    SpsModel(objects=[o for o in model.objects if o.id != "manifold"]).save(paths["sps_without_manifold"])
    with NetworkStore.open(paths["network"]) as store:  # a PR2 as recognition would store it
        pr1 = store.get_reference_point(store.reference_point_ids()[-1])
        pr2 = dataclasses.replace(pr1, id=None, kind="PR2", object_id="manifold", T_obj_pr=np.eye(4))
        store.add_reference_point(pr2)
    run_mission(paths["inspection"], paths["network"], paths["sps"], root / "res_inspection", "inspection")
    paths["res_inspection"] = root / "res_inspection"
    return paths


@pytest.fixture
def net(site, tmp_path) -> Path:
    """A copy of the site's network, alone in its folder."""
    return network_copy(site["network"], tmp_path / "net")


@pytest.fixture
def vcrn(capsys, monkeypatch):
    """Run ``vcrn ARGS`` as its entry point does; returns (exit status, stdout, stderr)."""

    def run(*args: object) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", ["vcrn", *(str(a) for a in args)])
        code = 0
        try:
            cli.main()
        except SystemExit as exit_:
            code = exit_.code or 0
        out, err = capsys.readouterr()
        return code, out, err

    return run


def assert_one_error_line(err: str, path: Path, words: str) -> None:
    """The run ended with one error line naming the file and the problem, and no other error."""
    lines = err.strip().splitlines()
    errors = [line for line in lines if line.startswith("vcrn: error:")]
    assert len(errors) == 1 and errors[0] == lines[-1], err
    assert str(path) in errors[0] and words in errors[0], errors[0]
    assert "Traceback" not in err


def test_show_lists_runs_and_points_and_changes_nothing(net, vcrn) -> None:
    before, mtime = file_state(net.parent), net.stat().st_mtime_ns
    code, out, _ = vcrn("network", "show", net)
    assert code == 0
    assert file_state(net.parent) == before and net.stat().st_mtime_ns == mtime
    with NetworkStore.open(net, readonly=True) as store:
        runs, points = store.runs(), list(store.reference_points())
    assert [r.kind for r in runs] == ["survey", "inspection"]
    assert f"{len(runs)} runs, {len(points)} reference points" in out
    assert "start-pair" in out  # the inspection's link
    cells = [[c.strip() for c in line.strip().strip("│").split("│")] for line in out.splitlines()]
    rows = {int(row[0]): row for row in cells if len(row) == 11 and row[1] in ("PR1", "PR2")}
    assert sorted(rows) == [p.id for p in points]
    names = {r.id: r.name for r in runs}
    for point in points:
        row = rows[point.id]
        assert row[1:4] == [point.kind, names[point.run_id], str(point.position_index)]
        assert [float(v) for v in row[4:7]] == pytest.approx(point.position_w1, abs=5e-4)
        assert row[7] == (point.object_id or "-")
        assert row[9] == str(len(point.features))
        # keypoint 8 + descriptor 32 + 3D point 12 bytes a feature, 16 a footprint vertex
        assert row[10] == str(len(point.features) * 52 + len(point.filming.footprint_xy) * 16)
    assert [row[7] for row in rows.values()].count("manifold") == 1


def test_show_lists_at_most_max_points(net, vcrn) -> None:
    code, out, _ = vcrn("network", "show", net, "--max-points", 2)
    assert code == 0
    with NetworkStore.open(net, readonly=True) as store:
        total = len(store.reference_point_ids())
    assert total > 2 and f"(the first 2 of {total})" in out


def test_plot_draws_pr1_and_pr2_footprints_over_the_trajectory(net, site, vcrn, tmp_path) -> None:
    before = file_state(net.parent)
    png = tmp_path / "map.png"
    trajectory = site["res_inspection"] / "trajectory_wcs1.tum"
    code, out, _ = vcrn("network", "plot", net, "--out", png, "--trajectory", trajectory)
    assert code == 0 and "x-y view" in out
    assert file_state(net.parent) == before
    rgb = cv2.imread(str(png))[:, :, ::-1].astype(int)
    assert rgb.shape[0] > 400 and rgb.shape[1] > 400

    def pixels_of(colour: tuple[int, int, int]) -> int:
        return int((np.abs(rgb - colour).sum(axis=2) < 30).sum())

    assert pixels_of((31, 119, 180)) > 20  # PR1 markers (matplotlib's tab:blue)
    assert pixels_of((255, 127, 14)) > 20  # the PR2 marker (tab:orange)


def test_top_view_looks_down_on_the_ground() -> None:
    # WCS1 z down (a down-looking survey camera's frame): seen from above with x to the right,
    # y (the camera's image-down) points down the page
    assert top_view(np.array([[0.0, 0.1, 0.99], [0.0, -0.1, 0.99]])) == (0, 1, True)
    assert top_view(np.array([[0.0, 0.0, -1.0]])) == (0, 1, False)  # WCS1 z up
    # WCS1 y down (a forward-looking camera such as KITTI's): x right, forward z up the page
    assert top_view(np.array([[0.0, 1.0, 0.1]])) == (0, 2, False)
    assert top_view(np.zeros((0, 3))) == (0, 1, False)


def test_camera_down_is_the_camera_axis_along_the_footprint_normal(net) -> None:
    with NetworkStore.open(net, readonly=True) as store:
        point = store.get_reference_point(1)
    R_w1_cam = point.T_w1_pr[:3, :3]
    assert np.allclose(camera_down(point), R_w1_cam[:, 2])  # down-looking: the optical axis
    T_w1_cam_forward = point.T_w1_pr.copy()
    T_w1_cam_forward[:3, :3] = R_w1_cam @ np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # looking ahead
    forward = dataclasses.replace(point, T_w1_pr=T_w1_cam_forward)
    assert np.allclose(camera_down(forward), T_w1_cam_forward[:3, 1])  # forward-looking: image down


def damage(path: Path, how: str) -> str:
    """Damage a network file; returns words its error message must contain."""
    if how == "newer-schema":
        connection = sqlite3.connect(path)
        connection.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
        connection.commit()
        connection.close()
        return f"schema version {SCHEMA_VERSION + 1} is newer"
    if how == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
        return "truncated"
    path.write_text("t x y z qx qy qz qw\n" * 50)
    return "not a vcrn network"


@pytest.mark.parametrize("how", ["newer-schema", "truncated", "not-a-network"])
@pytest.mark.parametrize("command", ["show", "plot"])
def test_network_commands_refuse_a_bad_file_untouched(net, vcrn, tmp_path, command, how) -> None:
    words = damage(net, how)
    before = file_state(net.parent)
    extra = ["--out", tmp_path / "map.png"] if command == "plot" else []
    code, out, err = vcrn("network", command, net, *extra)
    assert code == 2
    assert_one_error_line(err, net, words)
    assert file_state(net.parent) == before
    assert not (tmp_path / "map.png").exists()


@pytest.mark.parametrize(
    ("command", "how"),
    [
        ("inspect", "newer-schema"),
        ("inspect", "truncated"),
        ("inspect", "other-camera"),
        ("inspect", "sps-without-manifold"),
        ("survey", "newer-schema"),
        ("survey", "truncated"),
    ],
)
def test_runs_refuse_bad_input_and_leave_the_network_untouched(
    net, site, vcrn, tmp_path, command, how
) -> None:
    mission_path, sps = site["again"], site["sps"]
    if how in ("newer-schema", "truncated"):
        words = damage(net, how)
    elif how == "other-camera":
        mission_path, words = site["other_camera"], "camera differs"
    else:
        sps, words = site["sps_without_manifold"], "object ids manifold are not in the SPS model"
    before = file_state(net.parent)
    out_dir = tmp_path / "res"
    code, _, err = vcrn(command, mission_path, "--network", net, "--sps", sps, "--out", out_dir)
    assert code == 2
    assert_one_error_line(err, net, words)
    assert file_state(net.parent) == before
    assert not out_dir.exists()


def test_a_matching_sps_model_is_accepted(net, site, vcrn, tmp_path) -> None:
    """The counterpart of the SPS check: the same mission with the model that has 'manifold' runs."""
    code, _, err = vcrn(
        "inspect", site["again"], "--network", net, "--sps", site["sps"], "--out", tmp_path / "r"
    )
    assert code == 0, err
    assert (tmp_path / "r" / "summary.json").is_file()
