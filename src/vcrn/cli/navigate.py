"""``vcrn survey``, ``vcrn inspect`` and ``vcrn experiment``: navigate runs with the reference
network; the experiment also evaluates them against the simulator's ground truth and reports."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vcrn.cli.common import (
    Calib,
    ConfigFile,
    LeftTopic,
    PairTolerance,
    RightTopic,
    Settings,
    chosen_config,
    dataset_options,
    print_runs,
)
from vcrn.datasets import DatasetOptions, open_dataset
from vcrn.evaluation.experiment import SURVEY_RUN, assess_experiment, run_experiment
from vcrn.evaluation.report import write_evaluation
from vcrn.navigation.config import Config
from vcrn.navigation.kinds import RunKind
from vcrn.navigation.runner import run_mission
from vcrn.progress import console, progress_task
from vcrn.sim.overview import scene_backdrop

Mission = Annotated[Path, typer.Argument(help="Mission folder (ASL/EuRoC or KITTI) or ROS bag.")]
Network = Annotated[Path, typer.Option("--network", help="Reference network file (SQLite).")]
Sps = Annotated[Path | None, typer.Option("--sps", help="SPS model file (sps.yaml).")]
Out = Annotated[Path, typer.Option("--out", help="Result folder.")]
Step = Annotated[int, typer.Option("--step", min=1, help="One position every N frames.")]
Overwrite = Annotated[bool, typer.Option("--overwrite", help="Replace a non-empty result folder.")]


def _run(
    mission: Path,
    network: Path,
    sps: Path | None,
    out: Path,
    kind: RunKind,
    step: int,
    overwrite: bool,
    config: Config,
    options: DatasetOptions,
) -> None:
    with progress_task(f"{kind} {mission.name}") as bar:
        summary = run_mission(
            mission,
            network,
            sps,
            out,
            kind,
            step,
            overwrite,
            config,
            on_start=bar.start,
            on_position=bar.advance,
            dataset_options=options,
        )
    table = Table(title=f"{kind} {mission.name} -> {out}")
    table.add_column("reference")
    table.add_column("accepted", justify="right")
    table.add_column("rejected", justify="right")
    for name, counts in summary["references"].items():
        table.add_row(name, str(counts["accepted"]), str(counts["rejected"]))
    console.print(table)
    print(
        f"positions {summary['positions']}, distance {summary['distance_m']:.2f} m, linked: "
        f"{summary['linked']}, in WCS1 {summary['positions_in_wcs1']}, in SPS {summary['positions_in_sps']}, "
        f"VO median {summary['vo_ms_median']:.1f} ms, "
        f"reference median {summary['reference_ms_median'] or 0:.1f} ms"
    )


def _navigate_command(kind: RunKind, help_text: str) -> Callable[..., None]:
    """``vcrn survey`` or ``vcrn inspect``: the same options, another kind of run."""

    def command(
        mission: Mission,
        network: Network,
        out: Out,
        sps: Sps = None,
        step: Step = 1,
        overwrite: Overwrite = False,
        config: ConfigFile = None,
        settings: Settings = None,
        left: LeftTopic = None,
        right: RightTopic = None,
        calib: Calib = None,
        pair_tolerance_ms: PairTolerance = 1.0,
    ) -> None:
        options = dataset_options(left, right, calib, pair_tolerance_ms)
        _run(mission, network, sps, out, kind, step, overwrite, chosen_config(config, settings), options)

    command.__doc__ = help_text
    return command


survey_command = _navigate_command(
    RunKind.SURVEY,
    "Survey run: VO from the start, PR1s on the initial segment, PR2s where objects are recognised.",
)
inspect_command = _navigate_command(
    RunKind.INSPECTION, "Inspection run: link to the survey frame, reference PR1/PR2s, grow the network."
)


def experiment_command(
    sim: Annotated[Path, typer.Argument(help="Simulator output folder (vcrn simulate --out).")],
    out: Out,
    runs: Annotated[str, typer.Option("--runs", help="Working runs, comma-separated.")] = "near,far",
    overwrite: Overwrite = False,
    config: ConfigFile = None,
    settings: Settings = None,
) -> None:
    """The paper's experiment on a simulated site: survey, working runs, errors against ground truth,
    evaluation.json and the report."""
    names = tuple(r for r in runs.split(",") if r)
    total = sum(len(open_dataset(sim / n)) for n in (SURVEY_RUN, *names))
    with progress_task("experiment", total) as bar:
        results = run_experiment(
            sim,
            out,
            names,
            chosen_config(config, settings),
            on_position=bar.advance,
            overwrite=overwrite,
        )
    assessed = assess_experiment(sim, out, names, results)
    settings = {"simulator output": str(sim), "navigation results": str(out)}
    write_evaluation(assessed, out, settings, scene_backdrop(sim))
    print_runs(assessed)
    print(f"evaluation -> {out / 'evaluation.json'}; report -> {out / 'report.html'}")


def register(app: typer.Typer) -> None:
    app.command("survey")(survey_command)
    app.command("inspect")(inspect_command)
    app.command("experiment")(experiment_command)
