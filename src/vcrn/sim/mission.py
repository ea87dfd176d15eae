"""Simulate a scenario: build the scene, plan the runs, render and write them, draw the overview.

Everything is written into a hidden temporary sibling of the output folder and renamed into
place at the end, so an interrupted or failed simulation never leaves a folder that looks complete.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from vcrn.core.camera import StereoCamera
from vcrn.errors import InputError
from vcrn.folders import check_output_folder, replace_folder, staging_folder
from vcrn.progress import progress_bar
from vcrn.sim.nav import simulate_nav
from vcrn.sim.overview import write_overview
from vcrn.sim.scenario import Scenario, ScenarioError, WaterPreset
from vcrn.sim.trajectory import RunTrajectory, SceneGeometry, plan_run
from vcrn.sim.writer import StereoImages, write_run

FRAME_INDEX_STRIDE = 1_000_000


@dataclass(frozen=True)
class MissionSummary:
    """What a simulation wrote: the folder and the number of stereo frames per run."""

    out: Path
    frames: dict[str, int]


def _select_runs(scenario: Scenario, names: Sequence[str] | None) -> list[str]:
    if not names:
        return [r.name for r in scenario.runs]
    for name in names:
        scenario.run(name)
    return list(dict.fromkeys(names))


def _default_scene_factory(seed: int) -> SceneGeometry:
    from vcrn.sim.scene import build_scene

    return build_scene(seed=seed)


def _default_renderer_factory(
    scene: Any, camera: StereoCamera, water: str, seed: int, backend: str, T_left_right: Any
) -> Any:
    from vcrn.sim.render import make_renderer

    return make_renderer(scene, camera, water=water, seed=seed, backend=backend, T_left_right=T_left_right)


def _frames(
    renderer: Any, T_sps_cam: Any, first_index: int, every: int, advance: Callable[[], None]
) -> Iterator[StereoImages]:
    for i, T in enumerate(T_sps_cam):
        yield renderer.render(T, frame_index=first_index + i * every)
        advance()


def simulate(
    scenario: Scenario,
    out: str | Path,
    runs: Sequence[str] | None = None,
    water: WaterPreset | None = None,
    every: int = 1,
    seed: int | None = None,
    overwrite: bool = False,
    with_depth: bool = True,
    backend: str = "auto",
    progress: bool = True,
    source: str = "scenario",
    scene_factory: Callable[[int], SceneGeometry] = _default_scene_factory,
    renderer_factory: Callable[..., Any] = _default_renderer_factory,
) -> MissionSummary:
    """Render and write the scenario's runs (all, or ``runs``) into ``out``; see the module doc.

    ``every`` renders every N-th frame (the written rate is ``fps / every``); ``seed`` and ``water``
    override the scenario's. Bad input raises an ``InputError`` before anything is written; a
    run that cannot be flown names ``source`` (the scenario file or preset) in its message.
    """
    out = Path(out)
    if every < 1:
        raise InputError(f"--every must be at least 1, got {every}")
    names = _select_runs(scenario, runs)
    check_output_folder(out, overwrite)
    seed = scenario.seed if seed is None else seed
    water = scenario.water if water is None else water
    scenario = scenario.model_copy(update={"seed": seed, "water": water})

    scene = scene_factory(seed)
    try:
        trajectories: dict[str, RunTrajectory] = {
            name: plan_run(scenario.run(name), scenario.camera, scene, seed) for name in names
        }
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from exc
    camera = scenario.camera.stereo_camera()  # as calibrated: what sensor.yaml says
    filming_camera, T_left_right = scenario.camera.filming_rig()
    rate_hz = scenario.camera.fps / every
    run_index = {r.name: i for i, r in enumerate(scenario.runs)}

    tmp = staging_folder(out)
    frames_written: dict[str, int] = {}
    try:
        scene.sps_model.save(tmp / "sps.yaml")
        (tmp / "scenario.yaml").write_text(yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False))
        with progress_bar(disable=not progress) as bar:
            renderer = renderer_factory(
                scene, filming_camera, water=water, seed=seed, backend=backend, T_left_right=T_left_right
            )
            try:
                for name, traj in trajectories.items():
                    T_sps_cam = traj.T_sps_cam[::every]
                    task = bar.add_task(f"simulate {name}", total=len(T_sps_cam))
                    nav = simulate_nav(traj, scene, scenario.nav, seed).subsampled(every)
                    frames = _frames(
                        renderer,
                        T_sps_cam,
                        run_index[name] * FRAME_INDEX_STRIDE,
                        every,
                        lambda task=task: bar.advance(task),
                    )
                    frames_written[name] = write_run(
                        tmp / name,
                        camera,
                        rate_hz,
                        T_sps_cam,
                        nav,
                        scenario.nav,
                        traj.T_vehicle_cam,
                        frames,
                        with_depth,
                    )
            finally:
                renderer.close()
        write_overview(tmp / "overview.png", scene, camera, list(trajectories.values()))
        replace_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return MissionSummary(out, frames_written)
