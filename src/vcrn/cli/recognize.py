"""``vcrn recognize MISSION --sps sps.yaml [--frames a:b]``: SPS object recognition per frame.

Prints, for every frame, which object was recognised, the camera position in the object frame and
in the SPS frame, and, when the mission has ground truth (world = SPS frame, as the simulator
writes it), the position and rotation errors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from vcrn.core.geometry import inv_T, rotation_angle_deg
from vcrn.core.trajectory import Trajectory
from vcrn.datasets import open_dataset
from vcrn.datasets.sps import SpsModel, load_sps_model
from vcrn.errors import InputError
from vcrn.recognition.recognizer import RecognitionResult, recognize


def parse_frames(text: str | None, count: int) -> range:
    """Frame range ``a:b`` (b exclusive, either side may be empty) or a single index ``a``."""
    if text is None:
        return range(count)
    try:
        if ":" in text:
            start_text, stop_text = text.split(":", 1)
            start = int(start_text) if start_text.strip() else 0
            stop = int(stop_text) if stop_text.strip() else count
        else:
            start = int(text)
            stop = start + 1
    except ValueError as exc:
        raise InputError(f"--frames {text!r}: expected a:b with integers") from exc
    if not 0 <= start < stop <= count:
        raise InputError(f"--frames {text!r}: outside the mission's {count} frames (0:{count})")
    return range(start, stop)


def ground_truth_at(ground_truth: Trajectory | None, timestamp: float) -> np.ndarray | None:
    """``T_sps_cam`` at a frame time, or None without ground truth there."""
    if ground_truth is None:
        return None
    try:
        return ground_truth.interpolate(np.array([timestamp]), max_gap=0.06).poses[0]
    except ValueError:
        return None


def pose_errors(
    result: RecognitionResult, sps_model: SpsModel, T_sps_cam_true: np.ndarray
) -> tuple[float, float]:
    """Camera position error (m) and rotation error (deg) of an accepted result, object frame."""
    T_obj_cam_true = inv_T(sps_model.get(result.object_id).T) @ T_sps_cam_true
    position = float(np.linalg.norm(result.T_obj_cam[:3, 3] - T_obj_cam_true[:3, 3]))
    rotation = rotation_angle_deg(result.T_obj_cam[:3, :3].T @ T_obj_cam_true[:3, :3])
    return position, rotation


def _xyz(p: np.ndarray) -> str:
    return f"{p[0]:7.3f} {p[1]:7.3f} {p[2]:7.3f}"


def recognize_command(
    mission: Path = typer.Argument(..., help="mission folder (ASL/EuRoC or KITTI layout)"),  # noqa: B008
    sps: Path = typer.Option(..., "--sps", help="SPS model file (YAML)"),  # noqa: B008
    frames: str | None = typer.Option(None, "--frames", help="frame range a:b (b exclusive)"),
    objects: list[str] | None = typer.Option(  # noqa: B008
        None, "--object", help="only this object id (repeatable); default: every object"
    ),
) -> None:
    """Recognise SPS objects in each stereo pair and compute the camera pose in the object frame."""
    sps_model = load_sps_model(sps)
    if objects:
        for object_id in objects:
            if object_id not in {o.id for o in sps_model.objects}:
                raise InputError(f"{sps}: unknown SPS object id {object_id!r}")
    dataset = open_dataset(mission)
    selected = parse_frames(frames, len(dataset))
    console = Console()
    table = Table(title=f"recognition: {mission}")
    for column in (
        "frame",
        "object",
        "matched",
        "rms px",
        "conf",
        "cam in object [m]",
        "cam in SPS [m]",
    ):
        table.add_column(column)
    has_truth = dataset.ground_truth is not None
    if has_truth:
        table.add_column("err cm")
        table.add_column("err deg")
    errors: list[float] = []
    accepted = 0
    with Progress(console=console, transient=True) as progress:
        task = progress.add_task("recognising", total=len(selected))
        for index in selected:
            frame = dataset[index]
            result = recognize(frame, dataset.camera, sps_model, objects or None)
            row = [str(index)]
            if result.recognized:
                accepted += 1
                T_sps_cam = sps_model.get(result.object_id).T @ result.T_obj_cam
                row += [
                    result.object_id,
                    str(result.matched),
                    f"{result.residual_rms_px:.2f}",
                    f"{result.confidence:.2f}",
                    _xyz(result.T_obj_cam[:3, 3]),
                    _xyz(T_sps_cam[:3, 3]),
                ]
                T_sps_cam_true = ground_truth_at(dataset.ground_truth, frame.timestamp)
                if has_truth and T_sps_cam_true is not None:
                    position, rotation = pose_errors(result, sps_model, T_sps_cam_true)
                    errors.append(position)
                    row += [f"{100 * position:.1f}", f"{rotation:.2f}"]
                elif has_truth:
                    row += ["-", "-"]
            else:
                row += ["-", str(result.matched), "-", "-", result.reason[:60], ""]
                row += ["", ""] if has_truth else []
            table.add_row(*row)
            progress.advance(task)
    console.print(table)
    summary = f"{accepted} of {len(selected)} frames recognised"
    if errors:
        summary += (
            f"; position error vs ground truth: median {100 * np.median(errors):.1f} cm, "
            f"max {100 * np.max(errors):.1f} cm"
        )
    console.print(summary)


def register(app: typer.Typer) -> None:
    """Add ``vcrn recognize`` to the application."""
    app.command("recognize")(recognize_command)
