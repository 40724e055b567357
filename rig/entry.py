"""The `rig` console script. SIGTERM is handled from the first instant: the imports take
a second, and a rig terminated meanwhile must still say so and exit 130 as documented."""

from __future__ import annotations

import os
import signal
import sys


def _terminated_before_start(signum, frame) -> None:
    sys.stderr.write("rig: terminated (SIGTERM) before anything ran\n")
    os._exit(130)


def handle_sigterm_until_started() -> None:
    signal.signal(signal.SIGTERM, _terminated_before_start)


def main() -> None:
    handle_sigterm_until_started()
    from rig.cli import main as cli_main  # installs the handler that stops a run cleanly

    cli_main()
