"""The paper's experiment on a simulated site: survey, then the working runs against the network,
each evaluated against ground truth beside plain VO."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from vcrn.errors import InputError
from vcrn.evaluation import RunEvaluation, evaluate_run, finite_or_none
from vcrn.navigator import NavigatorConfig
from vcrn.runs import run_mission


def run_experiment(
    sim: Path,
    out: Path,
    working_runs: tuple[str, ...] = ("near", "far"),
    config: NavigatorConfig | None = None,
    on_position: Callable | None = None,
    overwrite: bool = False,
) -> dict[str, RunEvaluation]:
    """Navigate ``sim/survey`` then each working run with one network; evaluate the working runs."""
    out.mkdir(parents=True, exist_ok=True)
    network = out / "network.sqlite"
    if network.exists():
        if not overwrite:
            raise InputError(f"{network}: network exists (use --overwrite to start afresh)")
        network.unlink()
    sps = sim / "sps.yaml"
    run_mission(
        sim / "survey",
        network,
        sps,
        out / "survey",
        "survey",
        overwrite=True,
        config=config,
        on_position=on_position,
    )
    results = {}
    for name in working_runs:
        run_mission(
            sim / name,
            network,
            sps,
            out / name,
            "inspection",
            overwrite=True,
            config=config,
            on_position=on_position,
        )
        results[name] = evaluate_run(out / name, sim / name, sim / "survey")
    (out / "evaluation.json").write_text(json.dumps({k: _as_json(v) for k, v in results.items()}, indent=2))
    return results


def _as_json(ev: RunEvaluation) -> dict:
    net, vo, n = ev.rms_after_first_reference()
    return {
        "rms_after_first_reference": {
            "network_m": net,
            "plain_vo_m": vo,
            "positions": n,
            "ratio": net / vo if vo and np.isfinite(vo) else None,
        },
        "references": [asdict(r) for r in ev.references],
        "network_w1_error_m": [finite_or_none(x) for x in ev.network_w1],
        "network_sps_error_m": [finite_or_none(x) for x in ev.network_sps],
        "plain_vo_w1_error_m": [finite_or_none(x) for x in ev.plain_vo_w1],
    }
