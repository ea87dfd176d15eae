"""Snapshots of folders and networks, to show that a command left them as they were."""

from __future__ import annotations

import shutil
import sqlite3
from contextlib import closing
from pathlib import Path

from vcrn.network.store import NetworkStore


def file_state(directory: Path) -> dict[str, bytes]:
    """The bytes of every file in a directory, by name."""
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def folder_state(root: Path) -> dict[str, bytes]:
    """The bytes of every file under ``root``, by path relative to it."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def network_dump(path: Path) -> dict[str, list[tuple]]:
    """Every row of every table of a network, after a writable open has rolled back what a killed
    process left unfinished: equal dumps are the same network."""
    with NetworkStore.open(path):
        pass
    with closing(sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)) as db:
        tables = [
            r[0] for r in db.execute("SELECT name FROM sqlite_schema WHERE type = 'table' ORDER BY name")
        ]
        return {t: db.execute(f'SELECT * FROM "{t}" ORDER BY 1').fetchall() for t in tables}


def network_copy(network: Path, folder: Path) -> Path:
    """A copy of ``network`` alone in the new ``folder``, for a test to change or keep."""
    folder.mkdir()
    return Path(shutil.copyfile(network, folder / network.name))
