"""The ``vcrn`` command line: a thin typer layer over the library."""

from __future__ import annotations

import sys

import typer

from vcrn.errors import InputError

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)


@app.callback()
def _root() -> None:
    """vcrn: AUV navigation from stereo video with a virtual coordinate reference network."""


def main() -> None:
    """Entry point: bad input ends with one line on stderr and exit status 2."""
    try:
        app(standalone_mode=False)
    except InputError as exc:
        print(f"vcrn: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        print("vcrn: aborted", file=sys.stderr)
        sys.exit(130)
