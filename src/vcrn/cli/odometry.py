"""``vcrn odometry`` (stereo VO on a dataset folder) and ``vcrn synthetic`` (a built-in sequence)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import cv2
import numpy as np
import typer

from vcrn.cli.common import (
    Calib,
    ConfigFile,
    LeftTopic,
    PairTolerance,
    RightTopic,
    Settings,
    chosen_config,
    dataset_options,
)
from vcrn.config import dump_config
from vcrn.datasets.formats import write_trajectory
from vcrn.folders import check_output_file, fresh_output_folder
from vcrn.odometry.stereo_odometry import OdometryStep, run_odometry, trajectory_of
from vcrn.progress import console, progress_task
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence, write_kitti_folder


def odometry_command(
    dataset: Annotated[Path, typer.Argument(help="KITTI odometry or ASL/EuRoC folder, or a ROS bag.")],
    out: Annotated[Path, typer.Option("--out", help="Trajectory file to write.")],
    fmt: Annotated[Literal["tum", "kitti"], typer.Option("--format", help="Trajectory format.")] = "tum",
    step: Annotated[int, typer.Option("--step", min=1, help="Compute one position every N frames.")] = 1,
    max_frames: Annotated[
        int | None, typer.Option("--max-frames", min=1, help="Stop after N positions.")
    ] = None,
    threads: Annotated[int, typer.Option("--threads", min=1, help="OpenCV threads.")] = 1,
    left: LeftTopic = None,
    right: RightTopic = None,
    calib: Calib = None,
    pair_tolerance_ms: PairTolerance = 1.0,
    config: ConfigFile = None,
    settings: Settings = None,
) -> None:
    """Stereo visual odometry: one pose per processed frame, in the first camera's frame. The
    configuration it used goes beside the trajectory (OUT's name with .config.yaml)."""
    chosen = chosen_config(config, settings)
    cv2.setNumThreads(threads)
    ds = dataset_options(left, right, calib, pair_tolerance_ms).open(dataset)
    check_output_file(out, inputs=[dataset] + ([calib] if calib else []))
    total = len(range(0, len(ds), step))
    if max_frames is not None:
        total = min(total, max_frames)
    steps: list[OdometryStep] = []
    with progress_task(f"odometry {dataset.name}", total) as bar:
        for s in run_odometry(ds, chosen.odometry, step=step, max_frames=max_frames):
            s.features = None  # the trajectory is all we keep; features would grow memory per position
            steps.append(s)
            if s.status == "failed":
                console.print(f"[yellow]position {s.index}: tracking failed ({s.reason}); pose predicted")
            bar.advance()
    traj = trajectory_of(steps)
    write_trajectory(out, traj, fmt)
    out.with_name(f"{out.stem}.config.yaml").write_text(dump_config(chosen))
    ms = np.array([s.time_ms for s in steps])
    failures = sum(s.status == "failed" for s in steps)
    print(
        f"positions {len(steps)}, distance {traj.path_length():.2f} m, "
        f"median {np.median(ms):.1f} ms / mean {ms.mean():.1f} ms per frame, failures {failures} -> {out}"
    )


def synthetic_command(
    out: Annotated[Path, typer.Argument(help="Folder to write (KITTI layout).")],
    frames: Annotated[int, typer.Option("--frames", min=2, help="Number of stereo pairs.")] = 40,
    seed: Annotated[int, typer.Option("--seed", help="Texture and path seed.")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Write into a non-empty folder.")] = False,
) -> None:
    """Write a short 1200x900 stereo sequence over a real gravel texture, with ground truth."""
    fresh_output_folder(out, overwrite)
    seq = WarpedTextureSequence(WarpedTextureConfig(frames=frames, seed=seed))
    write_kitti_folder(seq, out)
    print(f"wrote {frames} stereo pairs with ground truth -> {out}")


def register(app: typer.Typer) -> None:
    app.command("odometry")(odometry_command)
    app.command("synthetic")(synthetic_command)
