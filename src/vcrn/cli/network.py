"""``vcrn network show`` and ``plot`` look into a reference network file; ``remove-run`` takes a
run out of it.

``show`` and ``plot`` open the network read-only: they never change the file. A file a command
cannot use (not a network, corrupt, truncated, of a newer schema) ends in one error line naming it.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from vcrn.datasets.formats import read_tum
from vcrn.errors import InputError
from vcrn.folders import check_output_file
from vcrn.network.points import ReferencePoint
from vcrn.network.store import NetworkStore

NetworkFile = Annotated[Path, typer.Argument(help="Reference network file (SQLite).")]
REPORT_WIDTH = 150  # columns of the tables when stdout is not a terminal (files, pipes)


def payload_bytes(point: ReferencePoint) -> int:
    """Bytes of what a point stores beyond its fixed fields: features, footprint, stereo pair."""
    arrays = (
        point.features.keypoints,
        point.features.descriptors,
        point.features.points_cam,
        point.filming.footprint_xy,
    )
    pair = point.stereo_pair
    images = 0 if pair is None else len(pair.left_png) + len(pair.right_png)
    return sum(a.nbytes for a in arrays) + images


def _stdout() -> Console:
    return Console() if sys.stdout.isatty() else Console(width=REPORT_WIDTH)


def _cm(metres: float) -> str:
    return f"{100 * metres:.1f}"


def show_command(
    network: NetworkFile,
    max_points: Annotated[
        int, typer.Option("--max-points", min=0, help="List at most N reference points.")
    ] = 200,
) -> None:
    """Tables of the network's runs and reference points."""
    with NetworkStore.open(network, readonly=True) as store:
        runs = store.runs()
        ids = store.reference_point_ids()
        points = [store.get_reference_point(i, with_stereo_pair=True) for i in ids[:max_points]]
        counts = {
            (r.id, kind): len(store.reference_point_ids(run_id=r.id, kind=kind))
            for r in runs
            for kind in ("PR1", "PR2")
        }
    print(f"{network}: {len(runs)} runs, {len(ids)} reference points")
    console = _stdout()
    run_table = Table(title="runs")
    for column in ("run", "name", "kind", "link", "linked at position", "via point", "PR1", "PR2"):
        run_table.add_column(column, justify="left" if column in ("name", "kind", "link") else "right")
    for r in runs:
        run_table.add_row(
            str(r.id),
            r.name,
            r.kind,
            r.link_method or "not linked",
            "-" if r.link_position_index is None else str(r.link_position_index),
            "-" if r.link_point_id is None else str(r.link_point_id),
            str(counts[r.id, "PR1"]),
            str(counts[r.id, "PR2"]),
        )
    console.print(run_table)

    names = {r.id: r.name for r in runs}
    shown = "" if len(points) == len(ids) else f" (the first {len(points)} of {len(ids)})"
    point_table = Table(title=f"reference points{shown}; positions in WCS1")
    for column in ("id", "type", "run", "position", "x (m)", "y (m)", "z (m)", "object",
                   "sigma (cm)", "features", "payload (bytes)"):  # fmt: skip
        point_table.add_column(column, justify="left" if column in ("type", "run", "object") else "right")
    for p in points:
        x, y, z = p.position_w1
        point_table.add_row(
            str(p.id),
            p.kind,
            names.get(p.run_id, str(p.run_id)),
            str(p.position_index),
            f"{x:.3f}",
            f"{y:.3f}",
            f"{z:.3f}",
            p.object_id or "-",
            _cm(p.sigma_m),
            str(len(p.features)),
            str(payload_bytes(p)),
        )
    console.print(point_table)


def plot_command(
    network: NetworkFile,
    out: Annotated[Path, typer.Option("--out", help="PNG file to write.")],
    trajectory: Annotated[
        list[Path] | None,
        typer.Option(
            "--trajectory",
            help="A run's WCS1 trajectory to draw under the points (RES/trajectory_wcs1.tum); repeatable.",
        ),
    ] = None,
) -> None:
    """Map of the PR1/PR2 footprints over the runs' paths (WCS1, top view), as a PNG."""
    from vcrn.network.plot import plot_network  # matplotlib only when plotting

    check_output_file(out, inputs=[network])
    trajectories = {}
    for path in trajectory or []:
        if path.is_file() and path.stat().st_size == 0:
            print(f"{path}: no WCS1 positions (the run was never linked); not drawn")
            continue
        trajectories[f"{path.parent.name}/{path.name}"] = read_tum(path)
    with NetworkStore.open(network, readonly=True) as store:
        runs = store.runs()
        points = list(store.reference_points())
    a, b, _ = plot_network(runs, points, out, trajectories, title=network.name)
    print(f"{len(points)} reference points of {len(runs)} runs (WCS1 {'xyz'[a]}-{'xyz'[b]} view) -> {out}")


def remove_run_command(
    network: NetworkFile,
    name: Annotated[str, typer.Argument(help="The run to remove (its mission folder's name).")],
    yes: Annotated[
        bool, typer.Option("--yes", help="Really remove it: the run and every point it formed.")
    ] = False,
) -> None:
    """Remove a run and the reference points it formed, in one transaction (a survey only as the
    last run; a run only while no other run is linked at one of its points)."""
    if not yes:
        raise InputError(f"{network}: removing run {name!r} deletes it and its points; add --yes to do it")
    with NetworkStore.open(network) as store:
        removed = store.remove_run(name)
    print(f"removed run {name!r} and its {removed} reference points from {network}")


def register(app: typer.Typer) -> None:
    """Add ``vcrn network show``, ``plot`` and ``remove-run``."""
    network_app = typer.Typer(
        no_args_is_help=True, help="Look into a reference network file, or remove a run."
    )
    network_app.command("show")(show_command)
    network_app.command("plot")(plot_command)
    network_app.command("remove-run")(remove_run_command)
    app.add_typer(network_app, name="network")
