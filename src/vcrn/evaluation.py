"""Evaluation against ground truth (never used by navigation): per-position error in WCS1 and in
the SPS frame for the network technique and for plain VO, and the error just before and just
after every accepted reference, as the paper's Figures 10 and 12 show them.

Ground truth for WCS1 is derived from the survey's ground truth:
``T_w1_cam(t) = inv(T_sps_cam_survey(t0)) @ T_sps_cam(t)``. Plain VO, the baseline, starts from the
true start pose in WCS1, as the paper compares it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vcrn.datasets import open_dataset
from vcrn.datasets.formats import read_tum
from vcrn.errors import InputError
from vcrn.geometry import inv_T
from vcrn.metrics import associate
from vcrn.odometry import run_odometry, trajectory_of
from vcrn.trajectory import Trajectory


@dataclass
class ReferenceRow:
    """One accepted reference: where, what, and the error of the positions around it."""

    position: int
    kind: str
    point_id: int | None
    vo_error_m: float | None
    before_m: float | None
    after_m: float | None


@dataclass
class RunEvaluation:
    """Errors of one navigated run, per position (metres; NaN where not estimated)."""

    timestamps: np.ndarray
    network_w1: np.ndarray
    network_sps: np.ndarray
    plain_vo_w1: np.ndarray
    references: list[ReferenceRow]

    def rms_after_first_reference(self) -> tuple[float, float, int]:
        """RMS error of the network and of plain VO over the positions from the first accepted
        PR1/PR2/recognition reference on (the start link excluded), and how many positions."""
        firsts = [r.position for r in self.references if r.kind != "start-link"]
        if not firsts:
            return float("nan"), float("nan"), 0
        sel = slice(min(firsts), None)
        net, vo = self.network_w1[sel], self.plain_vo_w1[sel]
        ok = np.isfinite(net) & np.isfinite(vo)
        return float(np.sqrt(np.mean(net[ok] ** 2))), float(np.sqrt(np.mean(vo[ok] ** 2))), int(ok.sum())


def errors_at(est: Trajectory, gt: Trajectory, timestamps: np.ndarray) -> np.ndarray:
    """Unaligned position error of an estimate at each of ``timestamps`` (NaN where it has none)."""
    out = np.full(len(timestamps), np.nan)
    if len(est) == 0:
        return out
    e, g = associate(est, gt, max_dt=1e-3)
    index = {round(t, 6): i for i, t in enumerate(timestamps)}
    for t, pe, pg in zip(e.timestamps, e.positions, g.positions, strict=True):
        if (i := index.get(round(t, 6))) is not None:
            out[i] = float(np.linalg.norm(pe - pg))
    return out


def _read_estimate(path: Path) -> Trajectory:
    """A result's TUM trajectory; empty when the run never reached that frame."""
    if not path.is_file() or path.stat().st_size == 0:
        return Trajectory([], [])
    return read_tum(path)


def evaluate_run(result: Path, mission: Path, survey_mission: Path, step: int = 1) -> RunEvaluation:
    """Evaluate a ``vcrn survey``/``inspect`` result folder against the missions' ground truth."""
    dataset = open_dataset(mission)
    survey = open_dataset(survey_mission)
    if dataset.ground_truth is None or survey.ground_truth is None:
        missing = mission if dataset.ground_truth is None else survey_mission
        raise InputError(f"{missing}: no ground truth (state_groundtruth_estimate0) to evaluate against")
    T_w1_sps = inv_T(survey.ground_truth.poses[0])
    gt_w1 = dataset.ground_truth.transformed(T_w1_sps)
    positions = json.loads((result / "positions.json").read_text())
    timestamps = np.array([p[1] for p in positions])
    network_w1 = errors_at(_read_estimate(result / "trajectory_wcs1.tum"), gt_w1, timestamps)
    network_sps = errors_at(_read_estimate(result / "trajectory_sps.tum"), dataset.ground_truth, timestamps)
    plain = trajectory_of(list(run_odometry(dataset, step=step)))
    T_w1_start = gt_w1.interpolate(plain.timestamps[:1], max_gap=1e-3).poses[0]
    plain_err = errors_at(Trajectory(plain.timestamps, T_w1_start @ plain.poses), gt_w1, timestamps)
    rows = []
    for line in (result / "events.jsonl").read_text().splitlines():
        event = json.loads(line)
        if not event["accepted"]:
            continue
        k = event["position"]
        errors = network_sps if event["kind"] in ("PR2", "recognition") else network_w1
        rows.append(
            ReferenceRow(
                k,
                event["kind"],
                event.get("id") if isinstance(event.get("id"), int) else None,
                finite_or_none(plain_err[k]),
                finite_or_none(errors[k - 1]) if k > 0 else None,
                finite_or_none(errors[k]),
            )
        )
    return RunEvaluation(timestamps, network_w1, network_sps, plain_err, rows)


def finite_or_none(x: float) -> float | None:
    """A float, or None where it is NaN or infinite (for JSON and tables)."""
    return float(x) if np.isfinite(x) else None
