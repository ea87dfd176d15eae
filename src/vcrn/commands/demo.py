"""``vcrn demo``: the paper's experiment from nothing. Simulate the ``paper`` preset (survey +
near- and far-start working runs), navigate them with one network (ground truth never read),
evaluate against ground truth beside plain VO, write the report and print a summary."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from vcrn.commands.evaluate import prepare_output, print_runs, write_evaluation
from vcrn.commands.odometry import console, progress_bar
from vcrn.datasets import open_dataset
from vcrn.experiment import SURVEY_RUN, assess_experiment, run_experiment
from vcrn.run_assessment import RunAssessment
from vcrn.sim.mission import simulate
from vcrn.sim.scenario import load_preset

PRESET = "paper"
WORKING_RUNS = ("near", "far")


@dataclass(frozen=True)
class DemoSettings:
    """How the preset is rendered: frame step and image size (the scenario itself is unchanged)."""

    every: int
    width: int
    height: int


FULL = DemoSettings(every=10, width=1200, height=900)
"""The frame step the preset was tuned at (one position per second), full resolution."""
QUICK = DemoSettings(every=10, width=600, height=450)
"""The same runs and positions at half the image size (for the test suite)."""


def run_demo(out: Path, settings: DemoSettings, overwrite: bool = False) -> list[RunAssessment]:
    """Simulate, navigate, evaluate and report into ``out`` (``sim/``, ``results/``, reports)."""
    prepare_output(out, overwrite)
    scenario = load_preset(PRESET)
    camera = scenario.camera.model_copy(update={"width": settings.width, "height": settings.height})
    scenario = scenario.model_copy(update={"camera": camera})
    sim, results = out / "sim", out / "results"
    names = (SURVEY_RUN, *WORKING_RUNS)
    simulate(
        scenario, sim, runs=list(names), every=settings.every, with_depth=False, source=f"preset {PRESET}"
    )
    sizes = {n: len(open_dataset(sim / n)) for n in names}
    with progress_bar() as bar:
        nav = bar.add_task("navigate survey + working runs", total=sum(sizes.values()))
        evaluations = run_experiment(sim, results, WORKING_RUNS, on_position=lambda _: bar.advance(nav))
    runs = assess_experiment(sim, results, WORKING_RUNS, evaluations)
    report_settings = {
        "scenario": f"built-in preset '{PRESET}' (runs {', '.join(names)})",
        "frame step (--every)": str(settings.every),
        "image size": f"{settings.width}x{settings.height}",
        "simulator output": str(sim),
        "navigation results": str(results),
    }
    write_evaluation(runs, out, report_settings)
    return runs


def demo_command(
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("vcrn-demo"),
    quick: Annotated[
        bool, typer.Option("--quick", help=f"Half-size images ({QUICK.width}x{QUICK.height}), same runs.")
    ] = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing output folder.")
    ] = False,
) -> None:
    """The paper's experiment on the built-in simulator: simulate, navigate, evaluate, report."""
    start = time.perf_counter()
    runs = run_demo(out, QUICK if quick else FULL, overwrite)
    print_runs(runs)
    console.print(f"demo took {time.perf_counter() - start:.0f} s")
    print(f"report -> {out / 'report.html'} and {out / 'report.md'}")


def register(app: typer.Typer) -> None:
    """Add ``vcrn demo`` to the CLI."""
    app.command("demo")(demo_command)
