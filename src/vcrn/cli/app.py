"""The ``vcrn`` command line: a thin typer layer over the library."""

from __future__ import annotations

import sys

import typer

from vcrn.cli import config, demo, evaluate, navigate, network, odometry, recognize, simulate
from vcrn.errors import InputError

app = typer.Typer(add_completion=False, no_args_is_help=True)


@app.callback()
def _root() -> None:
    """vcrn: AUV navigation from stereo video with a virtual coordinate reference network."""


for module in (demo, odometry, simulate, recognize, navigate, network, evaluate, config):
    module.register(app)


def main() -> None:
    """Entry point: bad input ends with one line on stderr and exit status 2."""
    try:
        app()
    except InputError as exc:
        print(f"vcrn: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("vcrn: aborted", file=sys.stderr)
        sys.exit(130)
