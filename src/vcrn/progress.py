"""The console that long vcrn work reports on (stderr, so stdout stays for results) and its
progress bar."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeRemainingColumn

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


@contextmanager
def progress_task(description: str, total: int) -> Iterator[Callable[..., None]]:
    """One task's progress bar, shown from its first step on: a job refused before any work
    ends with its one error line alone. Yields the function that advances it (any arguments are
    ignored, so it serves as a per-position callback)."""
    bar = progress_bar()
    task: TaskID | None = None

    def advance(*_: object) -> None:
        nonlocal task
        if task is None:
            bar.start()
            task = bar.add_task(description, total=total)
        bar.advance(task)

    try:
        yield advance
    finally:
        if task is not None:
            bar.stop()
