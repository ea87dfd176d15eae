"""``vcrn simulate``: render a scenario's runs into ASL/EuRoC mission folders with ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from vcrn.errors import InputError
from vcrn.sim.mission import simulate
from vcrn.sim.scenario import WaterPreset, load_preset, load_scenario


def simulate_command(
    out: Annotated[Path, typer.Option("--out", help="Output folder (SIM).")],
    scenario: Annotated[
        Path | None, typer.Argument(help="Scenario YAML file (default: the built-in --preset).")
    ] = None,
    preset: Annotated[
        str | None, typer.Option("--preset", help="Built-in scenario, e.g. 'paper' (the default).")
    ] = None,
    runs: Annotated[
        str | None, typer.Option("--runs", help="Comma-separated run names (default: all).")
    ] = None,
    water: Annotated[
        WaterPreset | None, typer.Option("--water", help="Water: none, clear, coastal, turbid.")
    ] = None,
    every: Annotated[int, typer.Option("--every", help="Render every N-th frame.")] = 1,
    seed: Annotated[int | None, typer.Option("--seed", min=0, help="Override the scenario's seed.")] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace a non-empty output folder.")
    ] = False,
    depth: Annotated[
        bool, typer.Option("--depth/--no-depth", help="Also write left depth maps (uint16 mm).")
    ] = True,
    backend: Annotated[
        Literal["auto", "gl", "raycast"],
        typer.Option("--backend", help="Renderer: auto (gl, else raycast), gl (moderngl EGL), raycast."),
    ] = "auto",
) -> None:
    """Simulate a survey and working runs over the virtual SPS cluster (stereo + ground truth)."""
    if scenario is not None and preset is not None:
        raise InputError("give either a scenario file or --preset, not both")
    if scenario is not None:
        chosen, source = load_scenario(scenario), str(scenario)
    else:
        chosen, source = load_preset(preset or "paper"), f"preset {preset or 'paper'}"
    names = [n.strip() for n in runs.split(",") if n.strip()] if runs else None
    summary = simulate(
        chosen,
        out,
        runs=names,
        water=water,
        every=every,
        seed=seed,
        overwrite=overwrite,
        with_depth=depth,
        backend=backend,
        source=source,
    )
    frames = ", ".join(f"{name} {n}" for name, n in summary.frames.items())
    typer.echo(f"wrote {summary.out} (stereo frames: {frames}); look at {summary.out / 'overview.png'}")


def register(app: typer.Typer) -> None:
    """Add ``vcrn simulate`` to the CLI."""
    app.command("simulate")(simulate_command)
