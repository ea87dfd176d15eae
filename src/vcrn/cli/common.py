"""What the commands share: the configuration options and the summary table of assessed runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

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
