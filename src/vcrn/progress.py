"""The console that long vcrn work reports on (stderr, so stdout stays for results) and its
progress bar."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

console = Console(stderr=True)


def progress_bar(disable: bool = False) -> Progress:
    """The progress bar every long vcrn job shows: description, bar, done / total, time left."""
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
        disable=disable,
    )
