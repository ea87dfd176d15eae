"""The ``vcrn`` command line: a thin typer layer over the library, and the one place where a
failure becomes what the user sees."""

from __future__ import annotations

import signal
import sqlite3
import sys
import traceback
from types import FrameType
from typing import Annotated

import typer

from vcrn.cli import bag, config, demo, evaluate, navigate, network, odometry, recognize, simulate
from vcrn.errors import InputError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False)
EXPECTED = (InputError, OSError, UnicodeError, sqlite3.Error)
"""Failures of the input or the machine, not of vcrn: one line, exit status 2."""
_debug = False


class Stopped(BaseException):
    """Ctrl-C or SIGTERM: unwinds the work in progress, so that it is rolled back and cleaned up."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="Show the traceback of any error.")] = False,
) -> None:
    """vcrn: AUV navigation from stereo video with a virtual coordinate reference network."""
    global _debug
    _debug = debug


for module in (demo, odometry, simulate, recognize, navigate, network, evaluate, config, bag):
    module.register(app)


def describe(exc: BaseException) -> str:
    """One line for an expected failure: the file first, where it has one."""
    if isinstance(exc, OSError) and not isinstance(exc, InputError) and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror or exc}"
    if isinstance(exc, UnicodeDecodeError):
        return f"not text ({exc.reason} at byte {exc.start})"
    if isinstance(exc, sqlite3.Error):
        return f"database error ({exc})"
    return " ".join(str(exc).split()) or type(exc).__name__


def _stop(signum: int, frame: FrameType | None) -> None:
    raise Stopped(signum)


def main() -> None:
    """Entry point. An expected failure ends with one line on stderr, ``vcrn: error: FILE:
    problem``, and exit status 2; Ctrl-C and SIGTERM stop with 130 and 143 once the work in progress
    is undone (a run's network writes rolled back, half-written output removed); anything else is a
    bug and keeps its traceback. ``vcrn --debug`` shows the traceback of every error."""
    previous = {signum: signal.signal(signum, _stop) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        app()
    except EXPECTED as exc:
        if _debug:
            traceback.print_exc()
        print(f"vcrn: error: {describe(exc)}", file=sys.stderr)
        sys.exit(2)
    except Stopped as stop:
        name = "Ctrl-C" if stop.signum == signal.SIGINT else signal.Signals(stop.signum).name
        print(f"vcrn: stopped ({name}); nothing unfinished was kept", file=sys.stderr)
        sys.exit(128 + stop.signum)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
