"""What the commands share: the configuration options and the summary table of assessed runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vcrn.datasets import DatasetOptions
from vcrn.evaluation.assessment import RunAssessment
from vcrn.evaluation.report import cm, verdict
from vcrn.navigation.config import Config, load_config
from vcrn.progress import console

ConfigFile = Annotated[
    Path | None,
    typer.Option("--config", help="Configuration YAML: the keys of `vcrn config dump` it changes."),
]
Settings = Annotated[
    list[str] | None,
    typer.Option("--set", help="Change one key, e.g. odometry.frontend.fast_threshold=16 (repeatable)."),
]

LeftTopic = Annotated[str | None, typer.Option("--left", help="ROS bag: the left image topic.")]
RightTopic = Annotated[str | None, typer.Option("--right", help="ROS bag: the right image topic.")]
Calib = Annotated[
    Path | None,
    typer.Option("--calib", help="Kalibr camchain.yaml: the cameras, instead of the mission's own."),
]
PairTolerance = Annotated[
    float,
    typer.Option("--pair-tolerance-ms", min=0.0, help="ROS bag: most left-right stamp gap."),
]


def dataset_options(
    left: str | None, right: str | None, calib: Path | None, tolerance_ms: float
) -> DatasetOptions:
    """The mission-reading options from the command line."""
    return DatasetOptions(left, right, calib, tolerance_ms * 1e-3)


def chosen_config(path: Path | None, settings: list[str] | None) -> Config:
    """The defaults, then ``--config``, then each ``--set`` in order."""
    return load_config(path, settings or ())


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
