"""``vcrn evaluate``: a navigation result against ground truth; tables on the console,
``evaluation.json``, plots and the report (HTML + Markdown) in the output folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from vcrn.cli.common import print_runs
from vcrn.datasets import open_dataset
from vcrn.errors import InputError
from vcrn.evaluation.assessment import assess_run, check_result_folder, load_ground_truth
from vcrn.evaluation.report import write_evaluation
from vcrn.folders import fresh_output_folder
from vcrn.progress import console, progress_task
from vcrn.sim.overview import scene_backdrop


def default_network(result: Path) -> Path | None:
    """The network beside a result: ``RES/network.sqlite`` or, for an experiment's run folder,
    ``RES/../network.sqlite``."""
    return next(
        (p for p in (result / "network.sqlite", result.parent / "network.sqlite") if p.is_file()), None
    )


def evaluate_command(
    result: Annotated[Path, typer.Argument(help="Result folder of vcrn survey / inspect.")],
    gt: Annotated[
        Path | None,
        typer.Option(
            "--gt", help="Ground truth: the run's mission folder (SIM/<run>) or a TUM/KITTI/ASL file."
        ),
    ] = None,
    survey_gt: Annotated[
        Path | None, typer.Option("--survey-gt", help="The survey's ground truth (defines WCS1).")
    ] = None,
    mission: Annotated[
        Path | None, typer.Option("--mission", help="The run's images for plain VO (default: --gt's folder).")
    ] = None,
    network: Annotated[
        Path | None, typer.Option("--network", help="Network file (default: beside the result).")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Output folder (default RES/evaluation).")] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing output folder.")
    ] = False,
) -> None:
    """Errors against ground truth (unaligned and SE(3)-aligned), plain VO beside the network, the
    reference points' true errors, timings; says what is missing where an input is."""
    check_result_folder(result)
    out = out or result / "evaluation"
    network = network or default_network(result)
    missions = [p for p in (gt, survey_gt, mission) if p is not None and p.is_dir()]
    held = [p for p in (gt, survey_gt, network) if p is not None and p.is_file()]
    fresh_output_folder(out, overwrite, inputs=missions + held, holders=[result])
    truth = load_ground_truth(gt) if gt is not None else None
    if gt is not None and truth is None:
        console.print(f"[yellow]{gt}: no ground truth in this folder")
    survey = load_ground_truth(survey_gt) if survey_gt is not None else None
    if survey_gt is not None and survey is None:
        raise InputError(f"{survey_gt}: no ground truth in this folder")
    images = open_dataset(mission) if mission is not None else None
    if (result / "trajectory_vo.tum").is_file():  # the navigator wrote its plain VO chain
        run = assess_run(result, truth, survey, network, vo_dataset=images)
    else:
        total = len(json.loads((result / "positions.json").read_text()))
        with progress_task(f"plain VO {result.name}", total) as bar:
            run = assess_run(result, truth, survey, network, vo_dataset=images, on_vo_position=bar.advance)
    print_runs([run])
    settings = {"result": str(result), "ground truth": str(gt), "survey ground truth": str(survey_gt)}
    backdrop = scene_backdrop(truth.sim_root) if truth is not None and truth.sim_root is not None else None
    html_path, md_path = write_evaluation([run], out, settings, backdrop)
    print(f"evaluation -> {out / 'evaluation.json'}; report -> {html_path}, {md_path}")


def register(app: typer.Typer) -> None:
    """Add ``vcrn evaluate`` to the CLI."""
    app.command("evaluate")(evaluate_command)
