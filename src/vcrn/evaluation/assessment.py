"""Everything the report says about one navigated run, gathered in one place (no plotting, no
HTML): the errors against ground truth (unaligned and SE(3)-aligned), plain VO beside them, the
true error of every stored reference point, the timing breakdown, the experiment targets, and what
could not be computed because an input is missing.

Ground truth is read here and only here, after navigation: nothing in it reaches the navigator.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from vcrn.core.geometry import inv_T
from vcrn.core.trajectory import Trajectory
from vcrn.datasets import StereoDataset, open_dataset
from vcrn.datasets.formats import read_trajectory
from vcrn.errors import InputError
from vcrn.evaluation.position_errors import (
    AlignedErrors,
    CostSummary,
    PointError,
    RunEvaluation,
    aligned_errors,
    cost_summary,
    evaluate_result,
    finite_or_none,
    read_estimate,
    reference_point_errors,
)
from vcrn.navigation.kinds import OBJECT_KINDS

RATIO_TARGET = 0.35
"""Network RMS over plain VO RMS after the first non-start-link reference (an experiment target)."""
MIN_PR1_REFERENCES = 2
MIN_OBJECT_REFERENCES = 1
PR1_AFTER_MARGIN_M = 0.03
"""After a PR1 reference the error may exceed the point's own true error by at most this."""
RESULT_FILES = ("positions.json", "events.jsonl", "summary.json")


@dataclass
class GroundTruth:
    """A run's ground truth: poses in its world frame, and whether that frame is the SPS frame."""

    trajectory: Trajectory
    in_sps: bool
    source: Path
    dataset: StereoDataset | None  # the images beside it (for plain VO), when it is a dataset folder
    sim_root: Path | None  # the simulator output it belongs to (scene for the top view)


def load_ground_truth(path: Path) -> GroundTruth | None:
    """Ground truth from a dataset folder (ASL/KITTI, simulator run) or a TUM/KITTI/ASL file; None
    when the folder has none. A simulator run (``sps.yaml`` beside it) is in the SPS frame."""
    if path.is_dir():
        dataset = open_dataset(path)
        if dataset.ground_truth is None or len(dataset.ground_truth) == 0:
            return None
        sim_root = path.parent if (path.parent / "sps.yaml").is_file() else None
        return GroundTruth(dataset.ground_truth, sim_root is not None, path, dataset, sim_root)
    if not path.is_file():
        raise InputError(f"{path}: ground truth not found (a dataset folder or a TUM/KITTI/ASL file)")
    sim_root = path.parent.parent if (path.parent.parent / "sps.yaml").is_file() else None
    return GroundTruth(read_trajectory(path), sim_root is not None, path, None, sim_root)


@dataclass
class Targets:
    """The experiment targets for one working run, computed from its evaluation."""

    ratio: float | None
    pr1_references: int
    object_references: int
    pr1_after_within_point_error: bool | None  # None: some point's true error unknown

    @property
    def ratio_ok(self) -> bool | None:
        """None where the ratio cannot be computed (no WCS1 ground truth or no plain VO)."""
        return None if self.ratio is None else self.ratio <= RATIO_TARGET

    @property
    def references_ok(self) -> bool:
        return self.pr1_references >= MIN_PR1_REFERENCES and self.object_references >= MIN_OBJECT_REFERENCES

    @property
    def hold(self) -> bool | None:
        """Ratio and reference counts both met (the headline of the report); None: unknown."""
        if self.ratio_ok is None:
            return None
        return self.ratio_ok and self.references_ok


@dataclass
class RunAssessment:
    """One run's evaluation with the inputs the plots need; ``missing`` lists what could not be
    computed and why, ``notes`` the assumptions made."""

    name: str
    kind: str
    result: Path
    summary: dict
    costs: CostSummary
    evaluation: RunEvaluation | None
    estimate_w1: Trajectory
    estimate_sps: Trajectory
    gt_w1: Trajectory | None
    gt_sps: Trajectory | None
    T_sps_w1_true: np.ndarray | None  # evaluation only: draws WCS1 estimates over the scene
    network_aligned: AlignedErrors | None
    plain_vo_aligned: AlignedErrors | None
    points: list[PointError]
    missing: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def rms_after_first_reference(self) -> tuple[float, float, int]:
        """Network and plain-VO RMS error in WCS1 over the positions from the first reference on
        (``RunEvaluation.first_reference``), and how many positions: NaN, NaN, 0 for a survey run,
        which is plain VO in WCS1, or where there is nothing to compare."""
        ev = self.evaluation
        if self.kind == "survey" or ev is None or ev.first_reference is None:
            return float("nan"), float("nan"), 0
        net, vo = ev.network_w1[ev.first_reference :], ev.plain_vo_w1[ev.first_reference :]
        ok = np.isfinite(net) & np.isfinite(vo)
        if not ok.any():
            return float("nan"), float("nan"), 0
        return float(np.sqrt(np.mean(net[ok] ** 2))), float(np.sqrt(np.mean(vo[ok] ** 2))), int(ok.sum())

    @property
    def targets(self) -> Targets | None:
        """The experiment targets; only for an evaluated inspection run."""
        if self.kind != "inspection" or self.evaluation is None:
            return None
        ev = self.evaluation
        net, vo, _ = self.rms_after_first_reference()
        ratio = net / vo if np.isfinite(net) and np.isfinite(vo) and vo > 0 else None
        point_error = {p.point_id: p.error_m for p in self.points}
        pr1 = [r for r in ev.references if r.kind == "PR1"]
        checks = []
        for r in pr1:
            own = point_error.get(r.point_id)
            checks.append(None if own is None or r.after_m is None else r.after_m <= own + PR1_AFTER_MARGIN_M)
        within = None if not checks or None in checks else all(checks)
        objects = sum(r.kind in OBJECT_KINDS for r in ev.references)
        return Targets(ratio, len(pr1), objects, within)

    def point_error(self, point_id: int | None) -> float | None:
        """The true error of a stored point, None where unknown."""
        return next((p.error_m for p in self.points if p.point_id == point_id), None)

    def as_json(self) -> dict:
        """A JSON-ready dict (floats or None, no NaN)."""
        out: dict = {
            "run": self.name,
            "kind": self.kind,
            "result": str(self.result),
            "missing": self.missing,
            "notes": self.notes,
            "costs": {**asdict(self.costs), "reference_to_vo_ratio": self.costs.reference_to_vo_ratio},
            "aligned": {
                "network_w1": _aligned_json(self.network_aligned),
                "plain_vo_w1": _aligned_json(self.plain_vo_aligned),
            },
            "points_formed": [asdict(p) for p in self.points if p.run == self.name],
        }
        ev = self.evaluation
        if ev is not None:
            net, vo, n = self.rms_after_first_reference()
            out["rms_after_first_reference"] = {
                "network_m": finite_or_none(net),
                "plain_vo_m": finite_or_none(vo),
                "positions": n,
            }
            out["references"] = [
                {**asdict(r), "point_error_m": self.point_error(r.point_id)} for r in ev.references
            ]
            out["timestamps"] = [float(t) for t in ev.timestamps]
            out["network_w1_error_m"] = [finite_or_none(x) for x in ev.network_w1]
            out["network_sps_error_m"] = [finite_or_none(x) for x in ev.network_sps]
            out["plain_vo_w1_error_m"] = [finite_or_none(x) for x in ev.plain_vo_w1]
        targets = self.targets
        if targets is not None:
            out["targets"] = {
                **asdict(targets),
                "ratio_ok": targets.ratio_ok,
                "references_ok": targets.references_ok,
                "hold": targets.hold,
            }
        return out


def _aligned_json(a: AlignedErrors | None) -> dict | None:
    if a is None:
        return None
    return {"ape": asdict(a.ape), "rpe": asdict(a.rpe)}


def check_result_folder(result: Path) -> None:
    """Refuse a folder that is not a ``vcrn survey``/``inspect`` result, naming the missing file."""
    if not result.is_dir():
        raise InputError(f"{result}: result folder not found")
    for name in RESULT_FILES:
        if not (result / name).is_file():
            raise InputError(f"{result}: not a vcrn result folder ({name} is missing)")


def assess_run(
    result: Path,
    gt: GroundTruth | None,
    survey_gt: GroundTruth | None = None,
    network: Path | None = None,
    run_name: str | None = None,
    vo_dataset: StereoDataset | None = None,
    evaluation: RunEvaluation | None = None,
    other_gt_w1: dict[str, Trajectory] | None = None,
    on_vo_position: Callable[[], None] | None = None,
) -> RunAssessment:
    """Evaluate one result folder with whatever ground truth is given.

    WCS1 ground truth: the survey's first pose when ``survey_gt`` is given; else the first pose of
    ``gt`` itself for a survey run, or for real data (ground truth not in the SPS frame: the
    convention without a survey); a simulated inspection run needs ``survey_gt`` for WCS1.
    ``evaluation`` skips the recomputation (plain VO included) when the caller has it already.
    ``other_gt_w1`` adds other runs' WCS1 ground truth (by run name) for their points' errors.
    """
    check_result_folder(result)
    summary = json.loads((result / "summary.json").read_text())
    kind = summary.get("kind", "?")
    name = run_name or (gt.source.name if gt is not None and gt.source.is_dir() else result.name)
    missing, notes = [], []
    gt_w1 = gt_sps = T_sps_w1 = None
    if gt is None:
        missing.append("ground truth of this run (--gt): no errors, no targets")
    else:
        T_w1_world = None
        if survey_gt is not None:
            T_w1_world = inv_T(survey_gt.trajectory.poses[0])
        elif kind == "survey" or not gt.in_sps:
            T_w1_world = inv_T(gt.trajectory.poses[0])
            if kind != "survey":
                notes.append("no survey ground truth: WCS1 taken as the first ground-truth pose of this run")
        else:
            missing.append("the survey's ground truth (--survey-gt): no WCS1 errors, no plain VO baseline")
        if T_w1_world is not None:
            gt_w1 = gt.trajectory.transformed(T_w1_world)
        if gt.in_sps:
            gt_sps = gt.trajectory
            T_sps_w1 = inv_T(T_w1_world) if T_w1_world is not None else None
        if evaluation is None:
            vo = vo_dataset if vo_dataset is not None else gt.dataset
            has_chain = (result / "trajectory_vo.tum").is_file()
            if vo is None and not has_chain and kind != "survey" and T_w1_world is not None:
                missing.append("the run's images (--mission): no plain VO baseline")
            evaluation = evaluate_result(
                result,
                gt.trajectory,
                T_w1_world,
                gt.in_sps,
                vo if kind != "survey" else None,
                int(summary.get("step", 1)),  # the frame step it was navigated with
                on_vo_position,
            )
    estimate_sps = read_estimate(result / "trajectory_sps.tum")
    if len(estimate_sps) and gt is not None and not gt.in_sps:
        missing.append("ground truth in the SPS frame: SPS errors not computed")
    points: list[PointError] = []
    if network is None or not network.is_file():
        missing.append("the network file (--network): no true errors of the reference points")
    else:
        gts = dict(other_gt_w1 or {})
        if gt_w1 is not None:
            gts[name] = gt_w1
        if survey_gt is not None:
            survey_name = survey_gt.source.name if survey_gt.source.is_dir() else "survey"
            gts.setdefault(
                survey_name, survey_gt.trajectory.transformed(inv_T(survey_gt.trajectory.poses[0]))
            )
        points = reference_point_errors(network, gts)
    estimate_w1 = read_estimate(result / "trajectory_wcs1.tum")
    plain = evaluation.plain_vo_trajectory_w1 if evaluation is not None else None
    return RunAssessment(
        name=name,
        kind=kind,
        result=result,
        summary=summary,
        costs=cost_summary(result),
        evaluation=evaluation,
        estimate_w1=estimate_w1,
        estimate_sps=estimate_sps,
        gt_w1=gt_w1,
        gt_sps=gt_sps,
        T_sps_w1_true=T_sps_w1,
        network_aligned=aligned_errors(estimate_w1, gt_w1) if gt_w1 is not None else None,
        plain_vo_aligned=aligned_errors(plain, gt_w1) if plain is not None and gt_w1 is not None else None,
        points=points,
        missing=missing,
        notes=notes,
    )
