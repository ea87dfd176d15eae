"""Output folders and files: the one check every command runs before any work, the marker that
tells a folder vcrn wrote, and the swap that makes a finished folder appear whole or not at all."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

from vcrn.errors import InputError

MARKER = ".vcrn-output"
"""The file in every output folder vcrn writes; ``--overwrite`` replaces only such a folder."""


class OutputFolderError(InputError):
    """An output path that cannot be used: a file where a folder goes (or the reverse), a
    non-empty folder without ``--overwrite`` or not written by vcrn, a place that cannot be
    written, or a path that is, holds or lies inside one of the command's inputs."""


def check_output_folder(
    out: Path, overwrite: bool, inputs: Iterable[Path] = (), holders: Iterable[Path] = ()
) -> None:
    """Refuse ``out`` before anything is computed or written: a path that is not a folder, one
    that is, holds or lies inside one of ``inputs`` (missions, simulations, the network), one that
    is or holds one of ``holders`` (inputs it may lie inside, as an evaluation inside its result
    folder), a non-empty folder unless ``overwrite``, a non-empty folder vcrn did not write (no
    ``MARKER``), and a place that cannot be written."""
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{out}: output path exists and is not a folder")
    _check_inputs(out, inputs)
    _check_inputs(out, holders, inside_allowed=True)
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise OutputFolderError(
                f"{out}: output folder exists and is not empty (use --overwrite to replace it)"
            )
        if not (out / MARKER).is_file():
            raise OutputFolderError(
                f"{out}: not a folder vcrn wrote (no {MARKER} in it); --overwrite replaces only those"
            )
    _check_writable(out)


def check_output_file(out: Path, inputs: Iterable[Path] = ()) -> None:
    """Refuse an output file path before any work: a folder, a folder that does not exist to hold
    it, a place that cannot be written, or one of the command's inputs or a file inside one."""
    if out.is_dir():
        raise OutputFolderError(f"{out}: is a folder; give the path of the file to write")
    parent = out.absolute().parent
    if parent.exists() and not parent.is_dir():
        raise OutputFolderError(f"{out}: {parent} is a file, not a folder")
    if not parent.exists():
        raise OutputFolderError(f"{out}: output folder {parent} does not exist")
    _check_inputs(out, inputs)
    _check_writable(out)


def fresh_output_folder(
    out: Path, overwrite: bool, inputs: Iterable[Path] = (), holders: Iterable[Path] = ()
) -> None:
    """An empty folder at ``out`` (with its ``MARKER``) to write into, after ``check_output_folder``."""
    check_output_folder(out, overwrite, inputs, holders)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / MARKER).touch()


def staging_folder(out: Path) -> Path:
    """A new hidden sibling of ``out`` (with its ``MARKER``) to write into before ``replace_folder``
    swaps it in."""
    out.parent.mkdir(parents=True, exist_ok=True)
    staged = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    (staged / MARKER).touch()
    return staged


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


def _check_inputs(out: Path, inputs: Iterable[Path], inside_allowed: bool = False) -> None:
    target = out.resolve()
    for path in inputs:
        held = path.resolve()
        if held == target or target in held.parents:
            raise OutputFolderError(f"{out}: output would replace the input {path}")
        if not inside_allowed and path.is_dir() and held in target.parents:
            raise OutputFolderError(f"{out}: output lies inside the input folder {path}")


def _check_writable(out: Path) -> None:
    """The nearest existing folder above ``out`` is a folder this process may write in (``out``
    is written beside itself and renamed into place)."""
    place = out.absolute().parent
    while not place.exists():
        place = place.parent
    if not place.is_dir():
        raise OutputFolderError(f"{out}: {place} is a file, not a folder")
    if not os.access(place, os.W_OK | os.X_OK):
        raise OutputFolderError(f"{out}: cannot write in {place} (permission denied or read-only)")
