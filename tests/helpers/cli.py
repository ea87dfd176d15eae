"""The command line run in this process as its entry point runs it, for tests of what a user sees
(starting a Python process and importing vcrn costs seconds per case)."""

from __future__ import annotations

import io
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout

from vcrn.cli import app


def run_vcrn(*args: object) -> subprocess.CompletedProcess:
    """``vcrn ARGS``: its exit status, stdout and stderr, as ``subprocess.run`` gives them."""
    argv, out, err = [str(a) for a in args], io.StringIO(), io.StringIO()
    saved, sys.argv = sys.argv, ["vcrn", *argv]
    code = 0
    try:
        with redirect_stdout(out), redirect_stderr(err):
            app.main()
    except SystemExit as exit_:
        code = exit_.code if isinstance(exit_.code, int) else 1
    finally:
        sys.argv = saved
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())
