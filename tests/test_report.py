"""`vcrn evaluate`, the plots and the report, on a small survey + inspection over the synthetic
textured seabed (ASL folders with ground truth written here; nothing read from /tmp)."""

from __future__ import annotations

import base64
import json
import re
import shutil

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from vcrn.cli import evaluate, navigate
from vcrn.core.geometry import exp_so3, inv_T, make_T
from vcrn.core.trajectory import Trajectory
from vcrn.datasets.formats import read_tum, write_tum
from vcrn.datasets.sps import SpsModel, SpsObject
from vcrn.errors import InputError
from vcrn.evaluation.assessment import assess_run, load_ground_truth
from vcrn.evaluation.report import PAPER_REFERENCES, paper_references
from vcrn.navigation.config import Config, NavigatorConfig
from vcrn.navigation.runner import run_mission
from vcrn.network.store import NetworkStore
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence

from helpers.asl_writer import write_asl

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out

CONFIG = WarpedTextureConfig(width=480, height=360, altitude=2.5, seed=4)
NAV = NavigatorConfig(
    pr1_spacing_m=0.25, survey_pr1_distance_m=1.0, recognition_every=10**9, reference_min_sigma_m=0.0
)  # a site a tenth of the real size: reference whenever it lowers the predicted error
PNG = b"\x89PNG\r\n\x1a\n"
SURVEY_ARC_M = 0.1  # not a straight line: the SE(3) alignment of APE is defined


def down_looking_path(start, end, yaw_start, yaw_end, n, arc_m=0.0) -> np.ndarray:
    """Camera poses T_world_cam from start to end (bowed sideways by ``arc_m``), looking down,
    the heading turning."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    poses = []
    for s in np.linspace(0.0, 1.0, n):
        R = exp_so3([0, 0, np.radians(yaw_start + s * (yaw_end - yaw_start))]) @ np.diag([1.0, -1.0, -1.0])
        poses.append(make_T(R, start + s * (end - start) + [0.0, arc_m * np.sin(np.pi * s), 0.0]))
    return np.stack(poses)


def write_mission(folder, world: WarpedTextureSequence, poses: np.ndarray, t0_s: float):
    """An ASL folder over the world's seabed; ground truth in the world frame."""
    seq = WarpedTextureSequence(CONFIG, poses)
    seq._texture, seq._origin = world._texture, world._origin  # one seabed for all runs
    cam = seq.camera
    frames = [seq[i] for i in range(len(seq))]
    stamps = (np.round((t0_s + seq.timestamps) * 1e9)).astype(np.int64)
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    write_asl(
        folder,
        stamps,
        [f.left for f in frames],
        [f.right for f in frames],
        np.eye(4),
        make_T(t=[cam.baseline, 0, 0]),
        K,
        stamps,
        poses,
    )
    return folder


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A survey along +x and an inspection run starting near it, navigated with one network."""
    root = tmp_path_factory.mktemp("site")
    world = WarpedTextureSequence(CONFIG, down_looking_path([-2, -2, 2.5], [3, 2, 2.5], 0, 0, 2))
    survey_path = down_looking_path([0, 0, 2.5], [1.5, 0, 2.5], 0, 5, 24, SURVEY_ARC_M)
    survey = write_mission(root / "sim" / "survey", world, survey_path, 0)
    near = write_mission(
        root / "sim" / "near", world, down_looking_path([0.4, 0.5, 2.6], [0.3, -0.6, 2.5], 25, 5, 20), 100
    )
    res, network = root / "res", root / "res" / "network.sqlite"
    res.mkdir()
    run_mission(survey, network, None, res / "survey", "survey", config=Config(navigator=NAV))
    run_mission(near, network, None, res / "near", "inspection", config=Config(navigator=NAV))
    return root, res, network


def cli(*args):
    app = typer.Typer()
    evaluate.register(app)
    app.command("noop")(lambda: None)  # a second command keeps "evaluate" a subcommand
    return CliRunner().invoke(app, ["evaluate", *map(str, args)])


@pytest.fixture(scope="module")
def evaluated(site):
    root, res, _ = site
    out = root / "eval_near"
    result = cli(
        res / "near", "--gt", root / "sim" / "near", "--survey-gt", root / "sim" / "survey", "--out", out
    )
    assert result.exit_code == 0, result.output + repr(result.exception)
    return root, out, json.loads((out / "evaluation.json").read_text())["near"], result.output


def test_evaluation_errors_are_the_unaligned_distances_to_ground_truth(site, evaluated):
    root, _, data, _ = evaluated
    est = read_tum(site[1] / "near" / "trajectory_wcs1.tum")
    survey_gt = load_ground_truth(root / "sim" / "survey").trajectory
    gt_w1 = load_ground_truth(root / "sim" / "near").trajectory.transformed(inv_T(survey_gt.poses[0]))
    expected = np.linalg.norm(est.positions - gt_w1.interpolate(est.timestamps, 1e-3).positions, axis=1)
    got = np.array(data["network_w1_error_m"], dtype=float)
    assert len(got) == len(est)
    np.testing.assert_allclose(got, expected, atol=1e-6)
    plain = np.array(data["plain_vo_w1_error_m"], dtype=float)
    assert plain[0] == pytest.approx(0.0, abs=1e-9), "plain VO starts at the true start pose"
    assert np.all(np.isfinite(plain))


def test_reference_rows_and_target_figures_follow_from_the_errors(evaluated):
    _, _, data, output = evaluated
    net = np.array(data["network_w1_error_m"], dtype=float)
    vo = np.array(data["plain_vo_w1_error_m"], dtype=float)
    for row in data["references"]:
        assert row["after_m"] == pytest.approx(net[row["position"]])
        assert row["vo_error_m"] == pytest.approx(vo[row["position"]])
    firsts = [r["position"] for r in data["references"] if r["kind"] != "start-link"]
    assert firsts, "the inspection run references the survey's PR1s"
    k = min(firsts)
    ratio = np.sqrt(np.mean(net[k:] ** 2)) / np.sqrt(np.mean(vo[k:] ** 2))
    assert data["targets"]["ratio"] == pytest.approx(ratio)
    assert data["targets"]["ratio_ok"] == (ratio <= 0.35)
    pr1 = sum(r["kind"] == "PR1" for r in data["references"])
    assert data["targets"]["pr1_references"] == pr1
    assert data["targets"]["references_ok"] is False, "no object reference without an SPS model"
    assert f"{ratio:.2f}" in output


def test_stored_points_true_errors_against_ground_truth(evaluated):
    root, _, data, _ = evaluated
    near_gt = load_ground_truth(root / "sim" / "near").trajectory
    survey_gt = load_ground_truth(root / "sim" / "survey").trajectory
    gt_w1 = near_gt.transformed(inv_T(survey_gt.poses[0]))
    formed = data["points_formed"]
    assert formed, "the inspection run adds PR1s where its predicted error is small"
    for p in formed:
        true = gt_w1.positions[p["position"]]  # one position per image (step 1)
        assert p["error_m"] == pytest.approx(np.linalg.norm(np.array(p["position_w1"]) - true))
    with_error = [r for r in data["references"] if r["kind"] == "PR1"]
    assert with_error and all(r["point_error_m"] is not None for r in with_error), "survey points known"


def test_report_is_self_contained_and_its_markdown_twin_links_existing_pngs(evaluated):
    _, out, data, _ = evaluated
    page = (out / "report.html").read_text()
    assert not re.search(r"""(src|href)=["'](?!data:)""", page), "no external resources"
    assert "http://" not in page and "https://" not in page
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) >= 2
    assert all(base64.b64decode(b)[:8] == PNG for b in images)
    md = (out / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(links) == len(images)
    assert all((out / link).read_bytes()[:8] == PNG for link in links)
    for name, position, vo, _, after in PAPER_REFERENCES:
        assert f"| paper (trajectory 2) | {name} | {position} | {vo:.1f} |" in md
        assert f"{after:.1f}" in md
    for text in ("271.3", "37.0", "13.6 %", "numpy", "opencv"):
        assert text in md and text in page
    ratio = data["targets"]["ratio"]
    assert f"{ratio:.2f}" in md


def test_paper_roles_are_chosen_from_the_accepted_references():
    from vcrn.evaluation.position_errors import ReferenceRow

    rows = [
        ReferenceRow(0, "start-link", 1, 0.0, None, 0.01),
        ReferenceRow(10, "PR1", 2, 0.1, 0.09, 0.02),
        ReferenceRow(11, "PR1", 2, 0.1, 0.02, 0.02),
        ReferenceRow(15, "recognition", None, 0.2, 0.1, 0.05),
        ReferenceRow(20, "PR1", 3, 0.3, 0.08, 0.03),
    ]
    chosen = paper_references(rows)
    assert [chosen[k].position for k in ("first PR1", "object (PR2)", "second PR1")] == [10, 15, 20]


def test_result_without_ground_truth_says_what_is_missing(site):
    root, res, _ = site
    out = root / "eval_no_gt"
    result = cli(res / "near", "--out", out)
    assert result.exit_code == 0, result.output + repr(result.exception)
    data = json.loads((out / "evaluation.json").read_text())["near"]
    assert any("ground truth" in m for m in data["missing"])
    assert "references" not in data and "targets" not in data
    assert data["costs"]["vo_ms_median"] > 0, "what it can: the timings"
    costs = data["costs"]
    assert 0 < costs["reference_cpu_ms_median"] <= 2 * costs["reference_ms_median"]  # one thread
    assert "missing ground truth" in result.output
    assert (out / "report.html").is_file()


def test_ground_truth_file_for_real_data_defines_wcs1_by_its_first_pose(site, tmp_path):
    """A TUM ground-truth file (no survey): WCS1 = the file's first pose; no images, no plain VO."""
    root, res, network = site
    gt = load_ground_truth(root / "sim" / "survey").trajectory
    write_tum(tmp_path / "gt.tum", Trajectory(gt.timestamps, gt.poses))
    run = assess_run(res / "survey", load_ground_truth(tmp_path / "gt.tum"), network=network)
    est = read_tum(res / "survey" / "trajectory_wcs1.tum")
    gt_w1 = gt.relative_to_first()
    np.testing.assert_allclose(
        run.evaluation.network_w1, np.linalg.norm(est.positions - gt_w1.positions, axis=1), atol=1e-6
    )
    assert run.network_aligned is not None and run.network_aligned.ape.rmse <= run.evaluation.network_w1.max()


def test_existing_output_folder_is_refused_unless_overwrite_and_written_by_vcrn(site, tmp_path):
    _, res, _ = site
    out = tmp_path / "eval"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = cli(res / "near", "--out", out)
    assert isinstance(result.exception, InputError) and "exists" in str(result.exception)
    result = cli(res / "near", "--out", out, "--overwrite")
    assert isinstance(result.exception, InputError) and "not a folder vcrn wrote" in str(result.exception)
    assert [p.name for p in out.iterdir()] == ["keep.txt"] and (out / "keep.txt").read_text() == "mine"
    (out / "keep.txt").unlink()
    assert cli(res / "near", "--out", out).exit_code == 0
    assert cli(res / "near", "--out", out, "--overwrite").exit_code == 0  # its own evaluation
    assert (out / "evaluation.json").is_file()


def test_a_folder_that_is_not_a_result_is_refused(tmp_path):
    result = cli(tmp_path, "--out", tmp_path / "eval")
    assert isinstance(result.exception, InputError) and "not a vcrn result folder" in str(result.exception)
    assert not (tmp_path / "eval").exists()


def test_plain_vo_is_rerun_on_the_images_for_a_result_without_its_vo_chain(site, evaluated, tmp_path):
    """Older results lack trajectory_vo.tum: plain VO then runs on the mission's images, and gives
    the same errors as the chain the navigator wrote."""
    root, res, network = site
    old = tmp_path / "near"
    shutil.copytree(res / "near", old)
    (old / "trajectory_vo.tum").unlink()
    survey = load_ground_truth(root / "sim" / "survey")
    run = assess_run(old, load_ground_truth(root / "sim" / "near"), survey, network)
    expected = np.array(evaluated[2]["plain_vo_w1_error_m"], dtype=float)
    np.testing.assert_allclose(run.evaluation.plain_vo_w1, expected, atol=1e-3)


def test_experiment_command_assesses_and_reports_every_run(site, tmp_path):
    """`vcrn experiment` on simulator-shaped folders: navigation, then the same assessment,
    evaluation.json and report as `vcrn demo`."""
    root, _, _ = site
    sim = tmp_path / "sim"
    shutil.copytree(root / "sim", sim)
    box = SpsObject(id="box", T_sps_obj=np.eye(4).tolist(), feature_points=np.eye(3).tolist())
    SpsModel(objects=[box]).save(sim / "sps.yaml")
    app = typer.Typer()
    navigate.register(app)
    out = tmp_path / "res"
    result = CliRunner().invoke(app, ["experiment", str(sim), "--out", str(out), "--runs", "near"])
    assert result.exit_code == 0, result.output + repr(result.exception)
    data = json.loads((out / "evaluation.json").read_text())
    assert set(data) == {"survey", "near"} and data["near"]["kind"] == "inspection"
    assert len(data["near"]["network_w1_error_m"]) == 20
    assert (out / "report.html").is_file() and "RMS error" in result.output


def test_plain_vo_is_rerun_at_the_step_the_run_was_navigated_with(site, tmp_path):
    """A run navigated at every second frame and lacking trajectory_vo.tum: its plain VO is rerun
    on every second frame too, and gives the errors of the chain the navigator wrote."""
    root, res, network = site
    copy = tmp_path / "net.sqlite"
    shutil.copyfile(network, copy)
    with NetworkStore.open(copy) as store:
        store.remove_run("near")
    out = tmp_path / "near"
    run_mission(root / "sim" / "near", copy, None, out, "inspection", step=2, config=Config(navigator=NAV))
    assert json.loads((out / "summary.json").read_text())["step"] == 2
    truth, survey = load_ground_truth(root / "sim" / "near"), load_ground_truth(root / "sim" / "survey")
    written = assess_run(out, truth, survey, copy).evaluation.plain_vo_w1
    (out / "trajectory_vo.tum").unlink()
    rerun = assess_run(out, truth, survey, copy).evaluation.plain_vo_w1
    assert len(rerun) == 10 and np.isfinite(rerun).all()
    np.testing.assert_allclose(rerun, written, atol=1e-3)
