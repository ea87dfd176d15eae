"""The paper's experiment on a simulated site: survey, then the working runs against the network,
each evaluated against ground truth beside plain VO."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from vcrn.core.geometry import inv_T
from vcrn.evaluation.assessment import RunAssessment, assess_run, load_ground_truth
from vcrn.evaluation.position_errors import RunEvaluation, evaluate_run
from vcrn.folders import fresh_output_folder
from vcrn.navigation.config import Config, write_config
from vcrn.navigation.runner import run_mission

SURVEY_RUN = "survey"


def run_experiment(
    sim: Path,
    out: Path,
    working_runs: tuple[str, ...] = ("near", "far"),
    config: Config | None = None,
    on_position: Callable | None = None,
    overwrite: bool = False,
) -> dict[str, RunEvaluation]:
    """Navigate ``sim/survey`` then each working run with one network; evaluate the working runs.
    ``out`` gets the network, a result folder per run and the ``config.yaml`` they all used."""
    fresh_output_folder(out, overwrite, inputs=[sim])
    config = config or Config()
    write_config(config, out)
    network = out / "network.sqlite"
    sps = sim / "sps.yaml"
    run_mission(
        sim / SURVEY_RUN,
        network,
        sps,
        out / SURVEY_RUN,
        "survey",
        overwrite=True,
        config=config,
        on_position=on_position,
    )
    results = {}
    for name in working_runs:
        run_mission(
            sim / name,
            network,
            sps,
            out / name,
            "inspection",
            overwrite=True,
            config=config,
            on_position=on_position,
        )
        results[name] = evaluate_run(out / name, sim / name, sim / SURVEY_RUN)
    return results


def assess_experiment(
    sim: Path, results: Path, working_runs: tuple[str, ...], evaluations: dict[str, RunEvaluation]
) -> list[RunAssessment]:
    """Survey and working runs of one experiment assessed against the simulator's ground truth,
    all in WCS1 (the survey's first true pose), ready for ``write_evaluation``."""
    survey = load_ground_truth(sim / SURVEY_RUN)
    T_w1_sps = inv_T(survey.trajectory.poses[0])
    gt = {n: load_ground_truth(sim / n) for n in (SURVEY_RUN, *working_runs)}
    gt_w1 = {n: g.trajectory.transformed(T_w1_sps) for n, g in gt.items()}
    network = results / "network.sqlite"
    runs = [assess_run(results / SURVEY_RUN, survey, survey, network, SURVEY_RUN, other_gt_w1=gt_w1)]
    runs += [
        assess_run(results / n, gt[n], survey, network, n, evaluation=evaluations[n], other_gt_w1=gt_w1)
        for n in working_runs
    ]
    return runs
