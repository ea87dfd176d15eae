"""The report's figures (matplotlib Agg, PNG), drawn from a ``RunAssessment``:

- error vs position, plain VO and the network on the same axes, the accepted references marked
  (paper Figures 10 and 12);
- the trajectories over the scene's top view with the reference points (Figures 9a and 11a);
- the survey run's error with the points it formed (Figure 9b).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Protocol

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vcrn.core.geometry import transform_points  # noqa: E402
from vcrn.evaluation.assessment import RunAssessment  # noqa: E402
from vcrn.navigation.kinds import OBJECT_KINDS  # noqa: E402

DPI = 110
COLOURS = {
    "network": "#1f77b4",
    "network_sps": "#9467bd",
    "plain_vo": "#ff7f0e",
    "truth": "black",
    "PR1": "#2ca02c",
    "object": "#d62728",
    "start-link": "#7f7f7f",
}
MARKERS = {"PR1": "v", "object": "*", "start-link": "s"}
VIEW_MARGIN_M = 3.0
LABEL_EVERY = 10


class Backdrop(Protocol):
    """What a top view draws under the trajectories, in the SPS frame: a site's seabed and
    structures. The caller that knows the site hands it in (the simulator's ``SceneBackdrop``)."""

    extent: tuple[float, float, float, float]  # x0, x1, y0, y1

    def draw(self, ax: plt.Axes, box: tuple[float, float, float, float]) -> None: ...


def _reference_group(kind: str) -> str:
    return "object" if kind in OBJECT_KINDS else kind


def _cm(x: np.ndarray) -> np.ndarray:
    return 100.0 * np.asarray(x, dtype=float)


def plot_error_vs_position(run: RunAssessment, path: Path) -> None:
    """Unaligned position error per position: plain VO and the network (WCS1, and SPS where the
    run is in it), each accepted reference marked at the error just after it."""
    ev = run.evaluation
    if ev is None:
        raise ValueError(f"{run.name}: no evaluation to plot")
    k = np.arange(len(ev.timestamps))
    fig, ax = plt.subplots(figsize=(11, 4.6), dpi=DPI)
    try:
        if np.isfinite(ev.plain_vo_w1).any():
            ax.plot(k, _cm(ev.plain_vo_w1), color=COLOURS["plain_vo"], lw=1.8, label="plain VO (WCS1)")
        ax.plot(k, _cm(ev.network_w1), color=COLOURS["network"], lw=1.8, label="network (WCS1)")
        if np.isfinite(ev.network_sps).any():
            ax.plot(
                k, _cm(ev.network_sps), color=COLOURS["network_sps"], lw=1.4, ls="--", label="network (SPS)"
            )
        labelled: set[str] = set()
        for r in ev.references:
            group = _reference_group(r.kind)
            if r.after_m is None:
                continue
            label = None if group in labelled else f"accepted {group} reference"
            labelled.add(group)
            ax.plot(
                r.position,
                100 * r.after_m,
                ls="none",
                marker=MARKERS[group],
                markersize=12 if group == "object" else 8,
                color=COLOURS[group],
                markeredgecolor="black",
                markeredgewidth=0.6,
                label=label,
                zorder=5,
            )
        title = f"{run.name}: position error against ground truth (unaligned)"
        if ev.first_reference is not None:
            ax.axvline(
                ev.first_reference, color="grey", ls=":", lw=1.2, label="first reference (RMS window starts)"
            )
            net, vo, n = run.rms_after_first_reference()
            if np.isfinite(net) and np.isfinite(vo) and vo > 0:
                rms = f"network {100 * net:.1f} cm, plain VO {100 * vo:.1f} cm ({net / vo:.2f}x)"
                title += f"; RMS after it: {rms}"
        ax.set(xlabel="position (one per processed stereo frame)", ylabel="error [cm]", title=title)
        ax.set_xlim(-0.5, max(len(k) - 0.5, 1))
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", ncols=2)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def plot_survey_error(run: RunAssessment, path: Path) -> None:
    """The survey's error in WCS1 and its predicted sigma, the positions where it formed PR1s and
    PR2s marked, each point's true error beside them (paper Figure 9b)."""
    ev = run.evaluation
    if ev is None:
        raise ValueError(f"{run.name}: no evaluation to plot")
    k = np.arange(len(ev.timestamps))
    fig, ax = plt.subplots(figsize=(11, 4.2), dpi=DPI)
    try:
        ax.plot(k, _cm(ev.network_w1), color=COLOURS["network"], lw=1.8, label="survey error (WCS1)")
        if np.isfinite(ev.network_sps).any():
            ax.plot(
                k,
                _cm(ev.network_sps),
                color=COLOURS["network_sps"],
                lw=1.4,
                ls="--",
                label="survey error (SPS)",
            )
        sigma = _predicted_sigma(run)
        if sigma is not None:
            ax.plot(k, _cm(sigma), color="grey", lw=1.0, ls=":", label="predicted sigma (WCS1)")
        own = [p for p in run.points if p.run == run.name]
        for kind, colour, marker in (("PR1", COLOURS["PR1"], "v"), ("PR2", COLOURS["object"], "*")):
            pts = [p for p in own if p.kind == kind]
            if not pts:
                continue
            for p in pts:
                ax.axvline(p.position, color=colour, lw=0.6, alpha=0.35)
            known = [p for p in pts if p.error_m is not None]
            ax.plot(
                [p.position for p in known],
                [100 * p.error_m for p in known],
                ls="none",
                marker=marker,
                markersize=12 if kind == "PR2" else 8,
                color=colour,
                markeredgecolor="black",
                markeredgewidth=0.6,
                label=f"{kind} formed here ({len(pts)}): its true error",
                zorder=5,
            )
        ax.set(
            xlabel="position",
            ylabel="error [cm]",
            title=f"{run.name}: survey run error and the reference points it formed",
        )
        ax.set_xlim(-0.5, max(len(k) - 0.5, 1))
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def _predicted_sigma(run: RunAssessment) -> np.ndarray | None:
    rows = json.loads((run.result / "positions.json").read_text())
    sigma = np.array([np.nan if r[2] is None else r[2] for r in rows], dtype=float)
    return sigma if np.isfinite(sigma).any() else None


def plot_trajectories(run: RunAssessment, path: Path, backdrop: Backdrop | None = None) -> None:
    """Top view: ground truth, the network estimate and plain VO, the stored reference points and
    this run's accepted references. In the SPS frame over the scene when the true ``T_sps_w1`` is
    known (simulator), else in WCS1 on plain axes."""
    T_sps_w1 = run.T_sps_w1_true
    in_sps = T_sps_w1 is not None
    to_view = (lambda p: transform_points(T_sps_w1, p)) if in_sps else (lambda p: np.asarray(p, float))
    tracks = []
    if run.gt_sps is not None and in_sps:
        tracks.append(("ground truth", run.gt_sps.positions, COLOURS["truth"], "--", 1.6))
    elif run.gt_w1 is not None:
        tracks.append(("ground truth", to_view(run.gt_w1.positions), COLOURS["truth"], "--", 1.6))
    plain = run.evaluation.plain_vo_trajectory_w1 if run.evaluation is not None else None
    if plain is not None and len(plain):
        tracks.append(("plain VO", to_view(plain.positions), COLOURS["plain_vo"], "-", 1.2))
    if len(run.estimate_w1):
        tracks.append(("network (WCS1)", to_view(run.estimate_w1.positions), COLOURS["network"], "-", 1.8))
    if in_sps and len(run.estimate_sps):
        tracks.append(("network (SPS)", run.estimate_sps.positions, COLOURS["network_sps"], ":", 1.8))
    if not tracks:
        raise ValueError(f"{run.name}: no trajectory to plot")
    xy = np.vstack([t[1][:, :2] for t in tracks])
    box = (
        xy[:, 0].min() - VIEW_MARGIN_M,
        xy[:, 0].max() + VIEW_MARGIN_M,
        xy[:, 1].min() - VIEW_MARGIN_M,
        xy[:, 1].max() + VIEW_MARGIN_M,
    )
    width = 10.0
    height = float(np.clip(width * (box[3] - box[2]) / (box[1] - box[0]), 4.0, 14.0)) + 0.8
    fig, ax = plt.subplots(figsize=(width, height), dpi=DPI)
    try:
        if backdrop is not None and in_sps:
            ex = backdrop.extent
            box = (max(box[0], ex[0]), min(box[1], ex[1]), max(box[2], ex[2]), min(box[3], ex[3]))
            backdrop.draw(ax, box)
        for label, p, colour, ls, lw in tracks:
            ax.plot(p[:, 0], p[:, 1], color=colour, ls=ls, lw=lw, label=label, zorder=4)
        _draw_points(ax, run, to_view)
        _draw_references(ax, run, to_view)
        if run.gt_w1 is not None:
            _label_positions(ax, run, to_view)
        frame = "SPS" if in_sps else "WCS1"
        ax.set(
            xlim=box[:2],
            ylim=box[2:],
            aspect="equal",
            xlabel=f"{frame} x [m]",
            ylabel=f"{frame} y [m]",
            title=f"{run.name}: trajectories and reference points (top view, {frame} frame)",
        )
        ax.legend(fontsize=8, loc="best", framealpha=0.9)
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def _draw_points(ax: plt.Axes, run: RunAssessment, to_view) -> None:
    """Stored points: PR1s of the survey, PR1s other runs added, PR2s (at their stored pose)."""
    groups = (
        ("survey PR1", lambda p: p.kind == "PR1" and p.run_kind == "survey", "o", "white", 6),
        ("PR1 added by working runs", lambda p: p.kind == "PR1" and p.run_kind != "survey", "o", "cyan", 5),
        ("PR2 (object reference point)", lambda p: p.kind == "PR2", "D", "#ffd54f", 7),
    )
    for label, keep, marker, colour, size in groups:
        pts = [p.position_w1 for p in run.points if keep(p)]
        if not pts:
            continue
        v = to_view(np.array(pts))
        ax.plot(
            v[:, 0],
            v[:, 1],
            ls="none",
            marker=marker,
            markersize=size,
            markerfacecolor=colour,
            markeredgecolor="black",
            markeredgewidth=0.7,
            label=f"{label} ({len(pts)})",
            zorder=5,
        )


def _draw_references(ax: plt.Axes, run: RunAssessment, to_view) -> None:
    """This run's accepted references, at the true position where they happened."""
    ev = run.evaluation
    if ev is None or run.gt_w1 is None:
        return
    labelled: set[str] = set()
    for r in ev.references:
        try:
            T = run.gt_w1.interpolate([ev.timestamps[r.position]], max_gap=1e-3).poses[0]
        except ValueError:
            continue
        group = _reference_group(r.kind)
        v = to_view(T[None, :3, 3])[0]
        ax.plot(
            v[0],
            v[1],
            ls="none",
            marker=MARKERS[group],
            markersize=14 if group == "object" else 9,
            color=COLOURS[group],
            markeredgecolor="black",
            markeredgewidth=0.6,
            label=None if group in labelled else f"accepted {group} reference",
            zorder=6,
        )
        labelled.add(group)


def _label_positions(ax: plt.Axes, run: RunAssessment, to_view) -> None:
    """Position numbers along the true track every ``LABEL_EVERY`` positions, and its start."""
    ev = run.evaluation
    if ev is None:
        return
    for k in range(0, len(ev.timestamps), LABEL_EVERY):
        try:
            T = run.gt_w1.interpolate([ev.timestamps[k]], max_gap=1e-3).poses[0]
        except ValueError:
            continue
        v = to_view(T[None, :3, 3])[0]
        ax.plot(
            v[0], v[1], marker="^" if k == 0 else "o", markersize=8 if k == 0 else 3, color="black", zorder=6
        )
        ax.annotate(
            "start" if k == 0 else str(k),
            v[:2],
            xytext=(4, 4),
            textcoords="offset points",
            fontsize=8,
            color="black",
            fontweight="bold",
            zorder=7,
            bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7},
        )
