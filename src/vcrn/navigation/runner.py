"""A survey or inspection run from files to files: mission folder + network + SPS model in,
trajectories (WCS2, WCS1, SPS, and the plain VO chain), ``events.jsonl`` and ``summary.json`` out."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vcrn.core.geometry import inv_T
from vcrn.core.trajectory import Trajectory
from vcrn.datasets import DatasetOptions
from vcrn.datasets.bag import is_bag
from vcrn.datasets.formats import write_tum
from vcrn.datasets.nav import read_nav_fixes
from vcrn.datasets.sps import SpsModel, load_sps_model
from vcrn.errors import InputError
from vcrn.folders import check_output_folder, replace_folder, staging_folder
from vcrn.navigation.config import Config, write_config
from vcrn.navigation.kinds import REFERENCE_KINDS, EventKind, RunKind
from vcrn.navigation.navigator import Navigator, PositionEstimate
from vcrn.network.store import NetworkStore


def run_mission(
    mission: Path,
    network: Path,
    sps_path: Path | None,
    out: Path,
    kind: str,
    step: int = 1,
    overwrite: bool = False,
    config: Config | None = None,
    on_position: Callable[[PositionEstimate], None] | None = None,
    dataset_options: DatasetOptions | None = None,
    on_start: Callable[[int], None] | None = None,
) -> dict:
    """Navigate one run and write its results, ``config.yaml`` with them; returns the summary.

    The run and the points it forms reach the network in one transaction, committed only once
    the results are written (into a staging folder that then replaces ``out``): a run that fails
    or is stopped leaves the network and ``out`` as they were. A survey that creates the network
    and fails removes it again. ``dataset_options``: a bag's topics, a Kalibr camchain.
    ``on_start`` gets the number of positions once the inputs are checked, before the first.
    """
    config = config or Config()
    check_output_folder(out, overwrite, inputs=[mission, network])
    dataset = (dataset_options or DatasetOptions()).open(mission)
    sps = load_sps_model(sps_path) if sps_path is not None else None
    nav = None if is_bag(mission) else read_nav_fixes(mission)
    name = mission.stem if mission.is_file() else mission.name  # a ROS 1 bag: its name without .bag
    created = kind == RunKind.SURVEY and not network.exists()
    store = NetworkStore.create(network) if created else NetworkStore.open(network)
    staged = None
    try:
        with store:
            _check_compatible(store, network, dataset.camera, sps, kind, name)
            staged = staging_folder(out)
            with store.transaction(f"store run {name!r}"):
                navigator = Navigator(store, dataset.camera, sps, name, kind, nav, config)
                frames = range(0, len(dataset), step)
                if on_start is not None:
                    on_start(len(frames))
                for i in frames:
                    estimate = navigator.process(dataset[i])
                    if on_position is not None:
                        on_position(estimate)
                run = store.get_run(navigator.run.id)
                summary = _summary(navigator, run.link_method, kind, step)
                _write(staged, navigator, run.T_w1_w2, summary, config)
        replace_folder(staged, out)
    except BaseException:
        if staged is not None:
            shutil.rmtree(staged, ignore_errors=True)
        if created:
            network.unlink(missing_ok=True)
        raise
    return summary


def _check_compatible(store, network, camera, sps: SpsModel | None, kind: str, name: str) -> None:
    cameras = store.cameras()
    if cameras and not any(_same_camera(camera, c) for c in cameras):
        raise InputError(f"{network}: the mission's camera differs from the one the network was built with")
    if sps is not None:
        known = {o.id for o in sps.objects}
        unknown = sorted(set(store.object_ids()) - known)
        if unknown:
            raise InputError(f"{network}: object ids {', '.join(unknown)} are not in the SPS model")
    runs = store.runs()
    if kind == RunKind.INSPECTION and not any(r.kind == RunKind.SURVEY for r in runs):
        raise InputError(f"{network}: the network has no survey run to inspect against")
    if kind == RunKind.SURVEY and any(r.kind == RunKind.SURVEY for r in runs):
        raise InputError(f"{network}: the network already has a survey run")
    if any(r.name == name for r in runs):
        raise InputError(f"{network}: a run named {name!r} is already stored")


def _same_camera(a, b) -> bool:
    return (a.width, a.height) == (b.width, b.height) and np.allclose(
        [a.fx, a.fy, a.cx, a.cy, a.baseline], [b.fx, b.fy, b.cx, b.cy, b.baseline], rtol=1e-6
    )


def _summary(nav: Navigator, link_method: str | None, kind: str, step: int) -> dict:
    events = nav.events
    vo_ms = [e.vo_ms for e in nav.estimates]
    references = [e for e in events if e["kind"] in REFERENCE_KINDS]
    ref_ms = [e["cost_ms"] for e in references]
    ref_cpu_ms = [e["cpu_ms"] for e in references]

    def count(kind_: str, accepted: bool) -> int:
        return sum(e["kind"] == kind_ and e["accepted"] == accepted for e in events)

    return {
        "kind": kind,
        "step": step,
        "positions": len(nav.estimates),
        "distance_m": round(nav.distance, 3),
        "linked": link_method,
        "positions_in_wcs1": sum(e.T_w1_cam is not None for e in nav.estimates),
        "positions_in_sps": sum(e.T_sps_cam is not None for e in nav.estimates),
        "references": {k: {"accepted": count(k, True), "rejected": count(k, False)} for k in EventKind},
        "vo_failures": sum(e.vo_status == "failed" for e in nav.estimates),
        "vo_ms_median": float(np.median(vo_ms)) if vo_ms else None,
        "reference_ms_median": float(np.median(ref_ms)) if ref_ms else None,
        "reference_cpu_ms_median": float(np.median(ref_cpu_ms)) if ref_cpu_ms else None,
    }


def _write(tmp: Path, nav: Navigator, T_w1_w2: np.ndarray | None, summary: dict, config: Config) -> None:
    """The result files, into the staging folder ``tmp``."""
    est = nav.estimates
    t = np.array([e.timestamp for e in est])
    if T_w1_w2 is not None:
        T_w2_w1 = inv_T(T_w1_w2)
        wcs2 = [T_w2_w1 @ e.T_w1_cam if e.T_w1_cam is not None else e.T_w2_cam for e in est]
    else:
        wcs2 = [e.T_w2_cam for e in est]
    write_tum(tmp / "trajectory_wcs2.tum", Trajectory(t, np.stack(wcs2)))
    # the odometry's own chain, untouched by references: plain VO on the same frames, for free
    write_tum(tmp / "trajectory_vo.tum", Trajectory(t, np.stack([e.T_w2_cam for e in est])))
    for name, attr in (("trajectory_wcs1.tum", "T_w1_cam"), ("trajectory_sps.tum", "T_sps_cam")):
        rows = [(e.timestamp, getattr(e, attr)) for e in est if getattr(e, attr) is not None]
        traj = (
            Trajectory([r[0] for r in rows], np.stack([r[1] for r in rows])) if rows else Trajectory([], [])
        )
        write_tum(tmp / name, traj)
    sigmas = [
        [e.index, e.timestamp, e.sigma_w1_m, e.sigma_sps_m, e.vo_status, round(e.vo_ms, 3)] for e in est
    ]
    (tmp / "positions.json").write_text(json.dumps(sigmas))
    (tmp / "events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in nav.events))
    (tmp / "summary.json").write_text(json.dumps(summary, indent=2))
    write_config(config, tmp)
