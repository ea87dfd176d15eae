"""Snapshots of folders, to show that a command left them as they were."""

from __future__ import annotations

from pathlib import Path


def file_state(directory: Path) -> dict[str, bytes]:
    """The bytes of every file in a directory, by name."""
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}
