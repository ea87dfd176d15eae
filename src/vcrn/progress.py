"""The console that long vcrn work reports on (stderr, so stdout stays for results) and its
progress bar."""

from __future__ import annotations

from collections.abc import Iterator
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


class ProgressTask:
    """One task's progress bar, shown from its ``start`` or first ``advance`` on, so that a job
    refused before any work ends with its one error line alone."""

    def __init__(self, description: str, total: int | None = None) -> None:
        self._bar = progress_bar()
        self._description = description
        self._total = total
        self._task: TaskID | None = None

    def start(self, total: int) -> None:
        """Show the bar with ``total`` steps (for a job that knows its size only once it began)."""
        self._total = total
        self._show()

    def advance(self, *_: object) -> None:
        """One step done; any arguments are ignored, so it serves as a per-position callback."""
        self._show()
        self._bar.advance(self._task)

    def _show(self) -> None:
        if self._task is None:
            self._bar.start()
            self._task = self._bar.add_task(self._description, total=self._total)

    def close(self) -> None:
        if self._task is not None:
            self._bar.stop()


@contextmanager
def progress_task(description: str, total: int | None = None) -> Iterator[ProgressTask]:
    """A ``ProgressTask`` that is closed at the end of the block."""
    task = ProgressTask(description, total)
    try:
        yield task
    finally:
        task.close()
