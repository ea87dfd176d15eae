"""A real ``vcrn survey`` or ``vcrn inspect`` that stops itself at a fixed point of the run, for
the tests that a stopped run leaves the network as it was.

    python tests/helpers/stop_at_point.py SIGNAL STOP -- COMMAND ARGS...

runs ``vcrn COMMAND ARGS...`` and sends itself SIGNAL (``KILL``, ``TERM`` or ``INT``) at STOP:
``position:K`` right after the K-th position is navigated, ``point:N`` right after the N-th
reference point is written, ``commit`` inside the run's final COMMIT with the transaction's pages
already spilled into the file (a tiny page cache), so that SQLite must roll back from its journal,
or ``create`` inside the creation of a new network. Nothing in the product changes; only this
process's methods are wrapped.
"""

from __future__ import annotations

import os
import signal
import sys

from vcrn.cli import app as cli
from vcrn.navigation.navigator import Navigator
from vcrn.network.store import NetworkStore


def stop_at(signum: int, stop: str) -> None:
    """Wrap the method that reaches STOP so that the process signals itself there."""
    where, _, count = stop.partition(":")
    n = int(count or 0)

    def signal_self(*_: object) -> None:
        os.kill(os.getpid(), signum)

    def signal_after_calls(cls: type, method_name: str) -> None:
        method, calls = getattr(cls, method_name), [0]

        def counted(self, *args):
            result = method(self, *args)
            calls[0] += 1
            if calls[0] == n:
                signal_self()
            return result

        setattr(cls, method_name, counted)

    if where == "position":
        signal_after_calls(Navigator, "process")
    elif where == "point":
        signal_after_calls(NetworkStore, "add_reference_point")
    elif where in ("commit", "create"):
        connect = NetworkStore._connect
        trigger = "COMMIT" if where == "commit" else "CREATE TABLE runs"

        def traced_connect(path, mode):
            connection = connect(path, mode)
            connection.execute("PRAGMA cache_size = 5")
            connection.set_trace_callback(
                lambda sql: signal_self() if sql.lstrip().startswith(trigger) else None
            )
            return connection

        NetworkStore._connect = staticmethod(traced_connect)
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    name, stop, separator, *command = sys.argv[1:]
    if separator != "--" or name not in ("KILL", "TERM", "INT"):
        raise SystemExit(__doc__)
    stop_at(getattr(signal, f"SIG{name}"), stop)
    sys.argv = ["vcrn", *command]
    cli.main()
    raise SystemExit("the command ended before its stop point")
