"""The `rig` console script. SIGTERM and Ctrl-C are handled from the first instant: the
imports take a second, and a rig stopped meanwhile must still say so in one line and exit
130 as documented, not die silently or print a traceback from deep inside an import."""

from __future__ import annotations

import os
import signal
import sys


def _stopped_before_start(signum, frame) -> None:
    how = "terminated (SIGTERM)" if signum == signal.SIGTERM else "interrupted"
    sys.stderr.write(f"rig: {how} before anything ran\n")
    os._exit(130)


def handle_signals_until_started() -> bool:
    """Install the start-up handlers; True if Ctrl-C's is ours (a shell may start us with it ignored)."""
    signal.signal(signal.SIGTERM, _stopped_before_start)
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return False
    signal.signal(signal.SIGINT, _stopped_before_start)
    return True


def main() -> None:
    ours = handle_signals_until_started()
    from rig.cli import main as cli_main  # installs the handler that stops a run cleanly

    if ours:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    cli_main()
