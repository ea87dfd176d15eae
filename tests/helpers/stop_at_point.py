"""A real ``vcrn survey`` that kills itself at a fixed point of the run, for the kill test.

    python tests/helpers/survey_killed_at_point.py N after-point|inside-next-point -- SURVEY ARGS...

runs the command line (``vcrn survey SURVEY ARGS...``) with ``NetworkStore.add_reference_point``
wrapped: right after the N-th point is stored (``after-point``), or inside the transaction of
point N+1 with all its rows written, just before its COMMIT (``inside-next-point``; a tiny page
cache makes SQLite spill the transaction's pages into the file first), the process sends itself
SIGKILL. Nothing in the product changes; only this process's store method is wrapped.
"""

from __future__ import annotations

import os
import signal
import sys

from vcrn.cli import app as cli
from vcrn.network.store import NetworkStore

MODES = ("after-point", "inside-next-point")


def _kill_self() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def kill_at_point(n: int, mode: str) -> None:
    """Wrap ``NetworkStore.add_reference_point`` so that the process dies at point ``n``."""
    store_point = NetworkStore.add_reference_point
    stored = 0

    def add_reference_point(store: NetworkStore, point):
        nonlocal stored
        if mode == "inside-next-point" and stored == n:
            store._connection.execute("PRAGMA cache_size = 5")
            store._connection.set_trace_callback(lambda sql: _kill_self() if sql == "COMMIT" else None)
        point_id = store_point(store, point)
        stored += 1
        if mode == "after-point" and stored == n:
            _kill_self()
        return point_id

    NetworkStore.add_reference_point = add_reference_point


if __name__ == "__main__":
    count, mode, separator, *survey_args = sys.argv[1:]
    if mode not in MODES or separator != "--":
        raise SystemExit(__doc__)
    kill_at_point(int(count), mode)
    sys.argv = ["vcrn", "survey", *survey_args]
    cli.main()
    raise SystemExit("the survey ended before the kill point")
