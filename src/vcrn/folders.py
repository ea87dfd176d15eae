"""Output folders: the one check every command runs before any work, and the swap that makes a
finished folder appear whole or not at all."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

from vcrn.errors import InputError


class OutputFolderError(InputError):
    """The output folder cannot be used: a file, a non-empty folder without ``--overwrite``, or a
    folder that is or holds one of the command's inputs."""


def check_output_folder(out: Path, overwrite: bool, inputs: Iterable[Path] = ()) -> None:
    """Refuse ``out`` before anything is computed or written: a path that is not a folder, a
    non-empty folder unless ``overwrite``, and a folder that is one of ``inputs`` or holds one."""
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{out}: output path exists and is not a folder")
    target = out.resolve()
    for path in inputs:
        held = path.resolve()
        if held == target or target in held.parents:
            raise OutputFolderError(f"{out}: output folder would replace the input {path}")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise OutputFolderError(
            f"{out}: output folder exists and is not empty (use --overwrite to replace it)"
        )


def fresh_output_folder(out: Path, overwrite: bool, inputs: Iterable[Path] = ()) -> None:
    """An empty folder at ``out`` to write into, after ``check_output_folder``."""
    check_output_folder(out, overwrite, inputs)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)


def staging_folder(out: Path) -> Path:
    """A new hidden sibling of ``out`` to write into before ``replace_folder`` swaps it in."""
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))


def replace_folder(staged: Path, out: Path) -> None:
    """Put the finished ``staged`` folder at ``out``; an old ``out`` is moved aside first and deleted
    only once the new one is in place."""
    if not out.exists():
        staged.rename(out)
        return
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    out.rename(old)
    staged.rename(out)
    shutil.rmtree(old)
