"""``vcrn demo``: the paper's experiment from nothing (``evaluation.demo``), with a summary."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from vcrn.cli.common import ConfigFile, Settings, chosen_config, print_runs
from vcrn.evaluation.demo import FULL, QUICK, run_demo
from vcrn.progress import console


def demo_command(
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("vcrn-demo"),
    quick: Annotated[
        bool, typer.Option("--quick", help=f"Half-size images ({QUICK.width}x{QUICK.height}), same runs.")
    ] = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing output folder.")
    ] = False,
    config: ConfigFile = None,
    settings: Settings = None,
) -> None:
    """The paper's experiment on the built-in simulator: simulate, navigate, evaluate, report."""
    start = time.perf_counter()
    runs = run_demo(out, QUICK if quick else FULL, overwrite, chosen_config(config, settings))
    print_runs(runs)
    console.print(f"demo took {time.perf_counter() - start:.0f} s")
    print(f"report -> {out / 'report.html'} and {out / 'report.md'}")


def register(app: typer.Typer) -> None:
    """Add ``vcrn demo`` to the CLI."""
    app.command("demo")(demo_command)
