"""Evaluation against ground truth (never used by navigation): per-position error in WCS1 and in
the SPS frame for the network technique and for plain VO, and the error just before and just
after every accepted reference, as the paper's Figures 10 and 12 show them.

Ground truth for WCS1 is derived from the survey's ground truth:
``T_w1_cam(t) = inv(T_sps_cam_survey(t0)) @ T_sps_cam(t)``. Plain VO, the baseline, starts from the
true start pose in WCS1, as the paper compares it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vcrn.core.geometry import inv_T
from vcrn.core.trajectory import Trajectory
from vcrn.datasets import StereoDataset, open_dataset
from vcrn.datasets.formats import read_tum
from vcrn.errors import InputError
from vcrn.evaluation.metrics import ErrorStats, ape, associate, rpe_translation
from vcrn.navigation.kinds import OBJECT_KINDS, REFERENCE_KINDS, EventKind
from vcrn.network.store import NetworkStore
from vcrn.odometry.stereo_odometry import run_odometry, trajectory_of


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
    plain_vo_trajectory_w1: Trajectory | None = None  # plain VO poses, anchored at the true start

    @property
    def first_reference(self) -> int | None:
        """The position of the first accepted PR1/PR2/recognition reference (the start link
        excluded): where the RMS comparison with plain VO starts."""
        firsts = [r.position for r in self.references if r.kind != EventKind.START_LINK]
        return min(firsts) if firsts else None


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


def read_estimate(path: Path) -> Trajectory:
    """A result's TUM trajectory; empty when the file is missing or the run never reached that frame."""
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
    return evaluate_result(result, dataset.ground_truth, T_w1_sps, True, dataset, step)


def evaluate_result(
    result: Path,
    gt: Trajectory,
    T_w1_gt: np.ndarray | None,
    gt_in_sps: bool,
    vo_dataset: StereoDataset | None,
    step: int = 1,
    on_vo_position: Callable[[], None] | None = None,
) -> RunEvaluation:
    """Evaluate a result folder against ground truth ``gt`` (poses in its own world frame).

    ``T_w1_gt`` maps that world frame into WCS1 (None: unknown, WCS1 errors stay NaN);
    ``gt_in_sps`` says whether the world frame is the SPS frame (the simulator's). Plain VO is the
    result's own odometry chain (``trajectory_vo.tum``); a result without one gets plain VO run on
    ``vo_dataset`` every ``step`` frames, when it is given (else its errors stay NaN). Either way
    it starts from the true start pose.
    """
    positions = json.loads((result / "positions.json").read_text())
    timestamps = np.array([p[1] for p in positions], dtype=float)
    nan = np.full(len(timestamps), np.nan)
    network_w1, plain_err, plain_w1 = nan.copy(), nan.copy(), None
    if T_w1_gt is not None:
        gt_w1 = gt.transformed(T_w1_gt)
        network_w1 = errors_at(read_estimate(result / "trajectory_wcs1.tum"), gt_w1, timestamps)
        plain = read_estimate(result / "trajectory_vo.tum")
        if len(plain) == 0 and vo_dataset is not None:
            plain = _plain_vo(vo_dataset, step, on_vo_position)
        if len(plain):
            T_w1_start = gt_w1.interpolate(plain.timestamps[:1], max_gap=1e-3).poses[0]
            plain_w1 = Trajectory(plain.timestamps, T_w1_start @ inv_T(plain.poses[0]) @ plain.poses)
            plain_err = errors_at(plain_w1, gt_w1, timestamps)
    network_sps = nan.copy()
    if gt_in_sps:
        network_sps = errors_at(read_estimate(result / "trajectory_sps.tum"), gt, timestamps)
    rows = []
    for line in (result / "events.jsonl").read_text().splitlines():
        event = json.loads(line)
        if not event["accepted"]:
            continue
        k = event["position"]
        errors = network_sps if event["kind"] in OBJECT_KINDS else network_w1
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
    return RunEvaluation(timestamps, network_w1, network_sps, plain_err, rows, plain_w1)


def _plain_vo(dataset: StereoDataset, step: int, on_position: Callable[[], None] | None) -> Trajectory:
    """Plain VO over every ``step``-th frame of ``dataset``."""
    steps = []
    for s in run_odometry(dataset, step=step):
        s.features = None  # only the poses are needed; features would grow memory per position
        steps.append(s)
        if on_position is not None:
            on_position()
    return trajectory_of(steps)


def finite_or_none(x: float) -> float | None:
    """A float, or None where it is NaN or infinite (for JSON and tables)."""
    return float(x) if np.isfinite(x) else None


@dataclass
class AlignedErrors:
    """Literature metrics of an estimate: APE after SE(3) Umeyama alignment, RPE over one position."""

    ape: ErrorStats
    rpe: ErrorStats


def aligned_errors(est: Trajectory, gt: Trajectory) -> AlignedErrors | None:
    """APE (SE(3)-aligned) and RPE of ``est`` against ``gt`` (same frame or not: alignment decides);
    None when fewer than 3 positions match in time or they lie on a line."""
    if len(est) == 0 or len(gt) == 0:
        return None
    try:
        e, g = associate(est, gt, max_dt=1e-3)
    except ValueError:
        return None
    if len(e) < 3:
        return None
    try:
        aligned = ape(e, g, align_se3=True)
    except ValueError:  # collinear positions: the alignment's rotation is undetermined
        return None
    return AlignedErrors(aligned, ErrorStats.of(rpe_translation(e, g, delta=1)))


@dataclass
class CostSummary:
    """Timing breakdown of a result, ms: VO per position, and each reference kind per attempt."""

    vo_ms_median: float | None
    vo_ms_mean: float | None
    per_kind: dict[str, dict[str, float | int]]  # kind -> attempts, median_ms, total_ms
    reference_ms_median: float | None  # PR1, PR2 and start-link attempts (the paper's 37 ms)
    reference_cpu_ms_median: float | None = None  # the same in CPU time (None in older results)

    @property
    def reference_to_vo_ratio(self) -> float | None:
        """Median reference cost over median VO cost (paper: 37 / 271.3 = 13.6 %)."""
        if self.reference_ms_median is None or not self.vo_ms_median:
            return None
        return self.reference_ms_median / self.vo_ms_median


def cost_summary(result: Path) -> CostSummary:
    """Timings from a result's ``positions.json`` (VO ms per position) and ``events.jsonl``."""
    positions = json.loads((result / "positions.json").read_text())
    vo_ms = np.array([p[5] for p in positions], dtype=float)
    per_kind: dict[str, list[float]] = {}
    ref_cpu_ms = []
    for line in (result / "events.jsonl").read_text().splitlines():
        event = json.loads(line)
        per_kind.setdefault(event["kind"], []).append(float(event["cost_ms"]))
        if event["kind"] in REFERENCE_KINDS and "cpu_ms" in event:
            ref_cpu_ms.append(float(event["cpu_ms"]))
    ref_ms = [c for kind in REFERENCE_KINDS for c in per_kind.get(kind, [])]
    return CostSummary(
        float(np.median(vo_ms)) if len(vo_ms) else None,
        float(np.mean(vo_ms)) if len(vo_ms) else None,
        {
            kind: {"attempts": len(c), "median_ms": float(np.median(c)), "total_ms": float(np.sum(c))}
            for kind, c in sorted(per_kind.items())
        },
        float(np.median(ref_ms)) if ref_ms else None,
        float(np.median(ref_cpu_ms)) if ref_cpu_ms else None,
    )


@dataclass
class PointError:
    """A stored reference point and the true error of its position ``T_w1_pr`` (metres)."""

    point_id: int
    kind: str
    run: str
    run_kind: str
    position: int
    sigma_m: float
    error_m: float | None  # None where that run's ground truth is not known
    object_id: str | None
    position_w1: tuple[float, float, float]


def reference_point_errors(network: Path, gt_w1_by_run: dict[str, Trajectory]) -> list[PointError]:
    """The true error of every stored point, from the ground truth (in WCS1) of the run that formed
    it, interpolated at the point's timestamp; the network file is opened read-only."""
    out = []
    with NetworkStore.open(network, readonly=True) as store:
        runs = {r.id: r for r in store.runs()}
        for point in store.reference_points():
            name, run_kind = runs[point.run_id].name, runs[point.run_id].kind
            gt = gt_w1_by_run.get(name)
            error = None
            if gt is not None and len(gt):
                try:
                    T_w1_true = gt.interpolate([point.timestamp], max_gap=1e-3).poses[0]
                    error = float(np.linalg.norm(point.position_w1 - T_w1_true[:3, 3]))
                except ValueError:
                    error = None
            out.append(
                PointError(
                    point.id,
                    point.kind,
                    name,
                    run_kind,
                    point.position_index,
                    point.sigma_m,
                    error,
                    point.object_id,
                    tuple(float(v) for v in point.position_w1),
                )
            )
    return out
