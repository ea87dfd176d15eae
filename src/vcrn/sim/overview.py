"""Top-view overview PNG of a simulated mission: the first picture a person looks at.

Seafloor relief (hill-shaded height), object outlines, each run's track with its start marker
and position numbers every 10 s (positions are numbered by seconds since the run's start, as in
the paper's figures), and the area the survey's first 25 s covers (where type-1 reference points
are formed).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LightSource  # noqa: E402

from vcrn.core.camera import StereoCamera  # noqa: E402
from vcrn.sim.coverage import covered_area, footprints, object_outline  # noqa: E402
from vcrn.sim.trajectory import RunTrajectory, SceneGeometry  # noqa: E402

GRID_STEP_M = 0.25
LABEL_EVERY_S = 10.0
SURVEY_INITIAL_S = 25.0
INITIAL_COVER_STEP_S = 1.0
VIEW_MARGIN_M = 8.0
TRACK_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf")


def _view_box(scene: SceneGeometry, runs: list[RunTrajectory]) -> tuple[float, float, float, float]:
    """The runs and objects with a margin, inside the seafloor extent."""
    xy = [traj.T_sps_cam[:, :2, 3] for traj in runs]
    xy += [np.asarray(object_outline(o).exterior.coords) for o in scene.sps_model.objects
           if object_outline(o).geom_type == "Polygon"]  # fmt: skip
    pts = np.vstack(xy)
    ex = scene.extent
    return (
        max(ex[0], pts[:, 0].min() - VIEW_MARGIN_M),
        min(ex[1], pts[:, 0].max() + VIEW_MARGIN_M),
        max(ex[2], pts[:, 1].min() - VIEW_MARGIN_M),
        min(ex[3], pts[:, 1].max() + VIEW_MARGIN_M),
    )


def draw_seafloor(ax: plt.Axes, scene: SceneGeometry, box: tuple[float, float, float, float]) -> None:
    """The seafloor's relief inside ``box`` (xmin, xmax, ymin, ymax) as a shaded height map."""
    xmin, xmax, ymin, ymax = box
    xs = np.arange(xmin, xmax + 1e-9, GRID_STEP_M)
    ys = np.arange(ymin, ymax + 1e-9, GRID_STEP_M)
    X, Y = np.meshgrid(xs, ys)
    Z = np.asarray(scene.seafloor_height(X.ravel(), Y.ravel()), dtype=float).reshape(X.shape)
    shaded = LightSource(azdeg=315, altdeg=45).shade(
        Z,
        cmap=plt.get_cmap("gist_earth"),
        vert_exag=2.0,
        dx=GRID_STEP_M,
        dy=GRID_STEP_M,
        blend_mode="soft",
    )
    ax.imshow(shaded, extent=(xmin, xmax, ymin, ymax), origin="lower", interpolation="bilinear")


def draw_objects(ax: plt.Axes, scene: SceneGeometry) -> None:
    """Each SPS object's outline, filled and labelled with its id."""
    for obj in scene.sps_model.objects:
        outline = object_outline(obj)
        if outline.geom_type != "Polygon":
            continue
        x, y = outline.exterior.xy
        ax.fill(x, y, facecolor="#ffd54f", edgecolor="black", linewidth=0.8, alpha=0.85, zorder=3)
        c = outline.centroid
        ax.annotate(obj.id, (c.x, c.y), fontsize=6, ha="center", va="center", zorder=6)


def _draw_initial_cover(
    ax: plt.Axes, scene: SceneGeometry, camera: StereoCamera, survey: RunTrajectory
) -> None:
    t = survey.timestamps - survey.timestamps[0]
    step = max(1, int(round(INITIAL_COVER_STEP_S / max(np.median(np.diff(t)), 1e-9)))) if len(t) > 1 else 1
    keep = np.flatnonzero(t <= SURVEY_INITIAL_S)[::step]
    T = survey.T_sps_cam[keep]
    ground = scene.seafloor_height(T[:, 0, 3], T[:, 1, 3])
    area = covered_area(footprints(camera, T, ground))
    for poly in getattr(area, "geoms", [area]):
        if poly.geom_type == "Polygon":
            x, y = poly.exterior.xy
            ax.fill(x, y, facecolor="white", edgecolor="white", alpha=0.25, linewidth=0.8, zorder=2)


def _draw_track(ax: plt.Axes, traj: RunTrajectory, colour: str, label_offset: tuple[int, int]) -> None:
    xy = traj.T_sps_cam[:, :2, 3]
    t = traj.timestamps - traj.timestamps[0]
    ax.plot(xy[:, 0], xy[:, 1], color=colour, linewidth=1.4, label=traj.name, zorder=4)
    ax.plot(*xy[0], marker="^", markersize=9, color=colour, markeredgecolor="black", zorder=5)
    ax.annotate(
        f"{traj.name} start",
        xy[0],
        xytext=label_offset,
        textcoords="offset points",
        fontsize=7,
        color=colour,
        fontweight="bold",
        zorder=6,
    )
    for label_t in np.arange(LABEL_EVERY_S, t[-1] + 1e-9, LABEL_EVERY_S):
        k = int(np.argmin(np.abs(t - label_t)))
        ax.plot(*xy[k], marker="o", markersize=3, color=colour, zorder=5)
        ax.annotate(
            f"{label_t:.0f}",
            xy[k],
            xytext=(3, -9),
            textcoords="offset points",
            fontsize=6,
            color=colour,
            zorder=6,
        )


def write_overview(path: Path, scene: SceneGeometry, camera: StereoCamera, runs: list[RunTrajectory]) -> None:
    """Draw the mission's top view into ``path`` (PNG)."""
    box = _view_box(scene, runs)
    xmin, xmax, ymin, ymax = box
    fig, ax = plt.subplots(figsize=(12, 12 * (ymax - ymin) / (xmax - xmin) + 0.8), dpi=120)
    try:
        draw_seafloor(ax, scene, box)
        if runs:
            _draw_initial_cover(ax, scene, camera, runs[0])
        draw_objects(ax, scene)
        for i, traj in enumerate(runs):
            offset = (6, 6 - 12 * (i % 3))
            _draw_track(ax, traj, TRACK_COLOURS[i % len(TRACK_COLOURS)], offset)
        ax.set(
            xlim=(xmin, xmax),
            ylim=(ymin, ymax),
            xlabel="SPS x [m]",
            ylabel="SPS y [m]",
            aspect="equal",
        )
        ax.set_title(
            f"vcrn simulated mission: position numbers = seconds since each run's start; "
            f"light area = {runs[0].name if runs else 'no run'}'s first {SURVEY_INITIAL_S:.0f} s",
            fontsize=9,
        )
        if runs:
            ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


class SceneBackdrop:
    """A simulated site as the backdrop of a report's top views (``evaluation.plots.Backdrop``)."""

    def __init__(self, scene: SceneGeometry) -> None:
        self.scene = scene
        self.extent = scene.extent

    def draw(self, ax: plt.Axes, box: tuple[float, float, float, float]) -> None:
        """The seafloor within ``box`` and every structure, in the SPS frame."""
        draw_seafloor(ax, self.scene, box)
        draw_objects(ax, self.scene)


def scene_backdrop(sim_root: Path) -> SceneBackdrop | None:
    """The site of a simulator output folder, rebuilt from its scenario's seed; None for a folder
    without a scenario (not the simulator's)."""
    from vcrn.sim.scenario import load_scenario
    from vcrn.sim.scene import build_scene

    scenario = sim_root / "scenario.yaml"
    if not scenario.is_file():
        return None
    return SceneBackdrop(build_scene(load_scenario(scenario).seed))
