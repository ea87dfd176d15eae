"""``vcrn evaluate``: a navigation result against ground truth; tables on the console,
``evaluation.json``, plots and the report (HTML + Markdown) in the output folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vcrn.commands.odometry import console, progress_bar
from vcrn.datasets import open_dataset
from vcrn.errors import InputError
from vcrn.report import cm, verdict, write_report
from vcrn.run_assessment import RunAssessment, assess_run, check_result_folder, load_ground_truth


def prepare_output(out: Path, overwrite: bool, keep: Path | None = None) -> None:
    """An empty output folder: an existing one is refused unless ``overwrite`` (then replaced);
    never one that holds ``keep`` (the inputs)."""
    if keep is not None and (out.resolve() == keep.resolve() or out.resolve() in keep.resolve().parents):
        raise InputError(f"{out}: output folder would replace the result folder {keep}")
    if out.exists():
        if not overwrite:
            raise InputError(f"{out}: output folder exists (use --overwrite to replace it)")
        if not out.is_dir():
            raise InputError(f"{out}: output path exists and is not a folder")
        shutil.rmtree(out)
    out.mkdir(parents=True)


def default_network(result: Path) -> Path | None:
    """The network beside a result: ``RES/network.sqlite`` or, for an experiment's run folder,
    ``RES/../network.sqlite``."""
    return next(
        (p for p in (result / "network.sqlite", result.parent / "network.sqlite") if p.is_file()), None
    )


def print_runs(runs: list[RunAssessment]) -> None:
    """One summary row per run on the console, then what is missing."""
    table = Table(
        title="RMS error (cm, unaligned) over the n positions after the first reference",
        caption="VO ms: median per position; ref ms: median reference attempt, wall clock / CPU",
    )
    for col in ("run", "n", "network", "plain VO", "ratio", "PR1/obj", "VO ms", "ref ms", "targets"):
        table.add_column(col, justify="right")
    for run in runs:
        net, vo, n = run.rms_after_first_reference()
        t = run.targets
        table.add_row(
            run.name,
            str(n) if n else "-",
            cm(net),
            cm(vo),
            "-" if t is None or t.ratio is None else f"{t.ratio:.2f}",
            "-" if t is None else f"{t.pr1_references}/{t.object_references}",
            _whole(run.costs.vo_ms_median),
            f"{_whole(run.costs.reference_ms_median)}/{_whole(run.costs.reference_cpu_ms_median)}",
            "-" if t is None else verdict(t.hold),
        )
    console.print(table)
    for run in runs:
        for text in run.missing:
            console.print(f"[yellow]{run.name}: missing {text}")
        for text in run.notes:
            console.print(f"[cyan]{run.name}: {text}")


def _whole(v: float | None) -> str:
    return "-" if v is None else f"{v:.0f}"


def write_evaluation(runs: list[RunAssessment], out: Path, settings: dict[str, str]) -> tuple[Path, Path]:
    """``evaluation.json``, the plots and the two reports into ``out``."""
    (out / "evaluation.json").write_text(json.dumps({r.name: r.as_json() for r in runs}, indent=2))
    return write_report(runs, out, settings)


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
    prepare_output(out, overwrite, keep=result)
    truth = load_ground_truth(gt) if gt is not None else None
    if gt is not None and truth is None:
        console.print(f"[yellow]{gt}: no ground truth in this folder")
    survey = load_ground_truth(survey_gt) if survey_gt is not None else None
    if survey_gt is not None and survey is None:
        raise InputError(f"{survey_gt}: no ground truth in this folder")
    images = open_dataset(mission) if mission is not None else None
    network = network or default_network(result)
    if (result / "trajectory_vo.tum").is_file():  # the navigator wrote its plain VO chain
        run = assess_run(result, truth, survey, network, vo_dataset=images)
    else:
        total = len(json.loads((result / "positions.json").read_text()))
        with progress_bar() as bar:
            task = bar.add_task(f"plain VO {result.name}", total=total)
            run = assess_run(
                result, truth, survey, network, vo_dataset=images, on_vo_position=lambda: bar.advance(task)
            )
    print_runs([run])
    settings = {"result": str(result), "ground truth": str(gt), "survey ground truth": str(survey_gt)}
    html_path, md_path = write_evaluation([run], out, settings)
    print(f"evaluation -> {out / 'evaluation.json'}; report -> {html_path}, {md_path}")


def register(app: typer.Typer) -> None:
    """Add ``vcrn evaluate`` to the CLI."""
    app.command("evaluate")(evaluate_command)
