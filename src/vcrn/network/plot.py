"""A map of a reference network: the PR1/PR2 footprints over the runs' paths, as a PNG.

The store keeps reference points, not trajectories, so each run's path is drawn through its own
points in position order; trajectories written by ``vcrn survey``/``vcrn inspect``
(``RES/trajectory_wcs1.tum``) can be drawn under them. The view is WCS1 seen from above, along
the WCS1 axis closest to the cameras' down direction: the seabed's top view for a down-looking
AUV camera (WCS1 z points down), the road's top view for a forward-looking one such as KITTI's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from vcrn.core.trajectory import Trajectory
from vcrn.network.points import ReferencePoint, Run

POINT_COLOURS = {"PR1": "tab:blue", "PR2": "tab:orange"}
AXIS_NAMES = "xyz"


def camera_down(point: ReferencePoint) -> np.ndarray:
    """The direction (3,) in WCS1 from the point's camera down to its ground: the camera axis, y
    (image down, a forward-looking camera) or z (optical axis, a down-looking one), closer to the
    normal of its footprint's plane."""
    R_w1_cam = point.T_w1_pr[:3, :3]
    normal = point.filming.T_w1_plane[:3, 2]
    closer = 1 if abs(normal @ R_w1_cam[:, 1]) > abs(normal @ R_w1_cam[:, 2]) else 2
    return R_w1_cam[:, closer]


def top_view(down_w1: np.ndarray) -> tuple[int, int, bool]:
    """How to draw WCS1 as a map seen from above, given the cameras' down directions (K, 3).

    Returns the two axes to draw (ascending; the dropped one is the axis closest to the mean down
    direction, z without cameras) and whether the second must point down the page so that the map
    is seen from above and not mirrored, as from beneath the ground.
    """
    down = np.mean(down_w1, axis=0) if len(down_w1) else np.array([0.0, 0.0, 0.0])
    dropped = int(np.argmax(np.abs(down))) if np.any(down) else 2
    first, second = (axis for axis in range(3) if axis != dropped)
    # screen right x screen up points at the viewer, i.e. up; e_first x e_second = +e_dropped if cyclic
    cyclic = (first, second, dropped) in ((0, 1, 2), (1, 2, 0), (2, 0, 1))
    return first, second, bool(down[dropped] * (1.0 if cyclic else -1.0) > 0)


def plot_network(
    runs: list[Run],
    points: list[ReferencePoint],
    out: Path,
    trajectories: dict[str, Trajectory] | None = None,
    title: str = "reference network",
) -> tuple[int, int, bool]:
    """Draw the map to ``out`` (PNG); returns how it shows WCS1 (``top_view``)."""
    trajectories = trajectories or {}
    footprints = {p.id: p.filming.footprint_w1() for p in points}
    a, b, invert_b = top_view(np.array([camera_down(p) for p in points]).reshape(-1, 3))

    fig = Figure(figsize=(9, 7), dpi=110)  # no pyplot: no global state, no display needed
    ax = fig.add_subplot()
    handles: list = []
    for name, trajectory in trajectories.items():
        (line,) = ax.plot(trajectory.positions[:, a], trajectory.positions[:, b], lw=1.0, alpha=0.8)
        line.set_label(f"trajectory {name}")
        handles.append(line)
    for point in points:
        vertices = footprints[point.id][:, [a, b]]
        colour = POINT_COLOURS[point.kind]
        ax.add_patch(Polygon(vertices, closed=True, fc=colour, ec=colour, alpha=0.12, lw=0.8))
    markers = "os^vD<>pP*"
    for n, run in enumerate(runs):
        own = sorted((p for p in points if p.run_id == run.id), key=lambda p: p.position_index)
        if not own:
            continue
        xyz = np.array([p.position_w1 for p in own])
        marker = markers[n % len(markers)]
        ax.plot(xyz[:, a], xyz[:, b], ls=":", lw=0.8, color="0.4")
        for kind, colour in POINT_COLOURS.items():
            of_kind = np.array([p.kind == kind for p in own])
            if of_kind.any():
                ax.scatter(xyz[of_kind, a], xyz[of_kind, b], s=22, marker=marker, c=colour, zorder=3)
        handles.append(
            Line2D(
                [],
                [],
                ls=":",
                color="0.4",
                marker=marker,
                mfc="white",
                mec="0.2",
                label=f"run {run.name} ({run.kind}): its points in order",
            )
        )
    for point in points:
        if point.kind == "PR2":
            ax.annotate(point.object_id, point.position_w1[[a, b]], fontsize=7, xytext=(3, 3),
                        textcoords="offset points")  # fmt: skip
    handles += [Patch(fc=c, ec=c, alpha=0.3, label=f"{k} footprint") for k, c in POINT_COLOURS.items()]
    ax.set_xlabel(f"WCS1 {AXIS_NAMES[a]} [m]")
    ax.set_ylabel(f"WCS1 {AXIS_NAMES[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    if invert_b:
        ax.invert_yaxis()
    ax.grid(True, lw=0.3)
    n_pr1 = sum(p.kind == "PR1" for p in points)
    ax.set_title(f"{title} (top view): {len(runs)} runs, {n_pr1} PR1, {len(points) - n_pr1} PR2")
    ax.legend(handles=handles, loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, format="png")
    return a, b, invert_b
