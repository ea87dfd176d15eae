"""The paper's experiment from nothing: simulate the ``paper`` preset (a survey and the near- and
far-start working runs), navigate them with one network (ground truth never read), evaluate them
against ground truth beside plain VO and write the report."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vcrn.datasets import open_dataset
from vcrn.evaluation.assessment import RunAssessment
from vcrn.evaluation.experiment import SURVEY_RUN, assess_experiment, run_experiment
from vcrn.evaluation.report import write_evaluation
from vcrn.folders import fresh_output_folder
from vcrn.navigation.config import Config, write_config
from vcrn.progress import progress_task
from vcrn.sim.mission import simulate
from vcrn.sim.overview import scene_backdrop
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


def run_demo(
    out: Path, settings: DemoSettings, overwrite: bool = False, config: Config | None = None
) -> list[RunAssessment]:
    """Simulate, navigate, evaluate and report into ``out`` (``sim/``, ``results/``, reports)."""
    fresh_output_folder(out, overwrite)
    config = config or Config()
    write_config(config, out)
    scenario = load_preset(PRESET)
    camera = scenario.camera.model_copy(update={"width": settings.width, "height": settings.height})
    scenario = scenario.model_copy(update={"camera": camera})
    sim, results = out / "sim", out / "results"
    names = (SURVEY_RUN, *WORKING_RUNS)
    simulate(
        scenario, sim, runs=list(names), every=settings.every, with_depth=False, source=f"preset {PRESET}"
    )
    sizes = {n: len(open_dataset(sim / n)) for n in names}
    with progress_task("navigate survey + working runs", sum(sizes.values())) as bar:
        evaluations = run_experiment(sim, results, WORKING_RUNS, config, on_position=bar.advance)
    runs = assess_experiment(sim, results, WORKING_RUNS, evaluations)
    report_settings = {
        "scenario": f"built-in preset '{PRESET}' (runs {', '.join(names)})",
        "frame step (--every)": str(settings.every),
        "image size": f"{settings.width}x{settings.height}",
        "simulator output": str(sim),
        "navigation results": str(results),
    }
    write_evaluation(runs, out, report_settings, scene_backdrop(sim))
    return runs
