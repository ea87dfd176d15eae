"""``vcrn bag info``: what a ROS bag holds that vcrn can use (image, camera-info and navigation
topics), to choose ``--left`` and ``--right``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vcrn.datasets.bag import is_bag, summarize_bag
from vcrn.errors import InputError
from vcrn.progress import console

bag_app = typer.Typer(no_args_is_help=True, help="ROS bags (ROS 1 .bag, ROS 2 sqlite3 or MCAP folders).")


@bag_app.command("info")
def info_command(
    bag: Annotated[Path, typer.Argument(help="ROS 1 .bag file or ROS 2 bag folder (metadata.yaml).")],
) -> None:
    """Image, camera-info and navigation topics with their message counts, rates and encodings."""
    if not bag.exists():
        raise InputError(f"{bag}: bag not found")
    if not is_bag(bag):
        raise InputError(f"{bag}: not a ROS bag (a .bag file, or a folder with metadata.yaml)")
    table = Table(title=str(bag))
    for col in ("topic", "type", "messages", "rate Hz", "encoding"):
        table.add_column(col, justify="right" if col in ("messages", "rate Hz") else "left")
    rows = list(summarize_bag(bag))
    for row in rows:
        rate = f"{row.rate_hz:.2f}" if row.rate_hz is not None else "-"
        table.add_row(row.topic, row.msgtype, str(row.count), rate, row.encoding or "-")
    console.print(table)
    if not rows:
        print(f"{bag}: no image, camera-info or navigation topics")
    for row in rows:
        print(f"{row.topic}\t{row.msgtype}\t{row.count}")


def register(app: typer.Typer) -> None:
    app.add_typer(bag_app, name="bag")
