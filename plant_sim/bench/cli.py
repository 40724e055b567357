"""`plant-sim`: the simulated stage as a process.

    plant-sim --transport slcan --slcan-ports 2 --seed 0 --speed max
    plant-sim --stage stepper ...      # the open-loop stepper stage instead (docs/stepper.md)
    {"transport": "slcan", "can": ["/dev/pts/5", "/dev/pts/6"], "telemetry": "/dev/pts/7", ...,
     "pid": 4242, "params_version": "2026.12-1", "soft_limit_m": 0.0395}

It prints its endpoints as one JSON line on stdout, then serves until SIGTERM or SIGINT,
or, with --exit-with-parent (the rig passes it), until the process that started it ends.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import sys
import threading
import traceback

from ..model.any_stage import AnyStage
from ..model.overrides import load_params_json
from ..model.params import PARAMS_VERSION, StageParams
from ..model.stage import Stage
from ..model.stepper import StepperStage
from ..model.stepper_params import STEPPER_PARAMS_VERSION
from .pacing import parse_speed
from .server import Server
from .telemetry_port import TelemetryPort
from .transports import BusTransport, LossyTransport, SlcanTransport

STAGES = ("dc", "stepper")  # --stage: which simulated stage answers
EXIT_CRASHED = 70  # the stage's simulation raised (EX_SOFTWARE)


class _Refused(ValueError):
    pass


class _CheckingParser(argparse.ArgumentParser):
    def error(self, message):  # a check (check_arguments), not the command line: no usage, no exit
        raise _Refused(message)


def _parser(checking: bool = False) -> argparse.ArgumentParser:
    p = (_CheckingParser if checking else argparse.ArgumentParser)(
        prog="plant-sim", description="The simulated XY stage behind CAN and a telemetry pty.",
        allow_abbrev=False)  # an option is spelt in full: the rig reads them back from run.json
    p.add_argument("--transport", choices=("socketcan", "slcan", "virtual"), default="slcan")
    p.add_argument("--channel", default=None, help="socketcan interface (default vcan0) or virtual channel")
    p.add_argument("--slcan-ports", type=int, default=2, help="slcan adapters on pseudo-ttys, on one bus")
    p.add_argument("--stage", choices=STAGES, default="dc",
                   help="dc: the paper's DC stage (closed loop, the default); stepper: the open-loop stepper stage "
                        "(Keyence VHX-6000-like, docs/stepper.md)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", default="realtime", help="realtime, max, or a factor of real time")
    p.add_argument("--idle-speed", type=float, default=1000.0,
                   help="with --speed max: at most this factor of real time while the stage is quiescent")
    p.add_argument("--drop-rate", type=float, default=0.0, help="fault injection: drop this fraction of CAN frames")
    p.add_argument("--telemetry", action=argparse.BooleanOptionalAction, default=True,
                   help="serve telemetry on a pseudo-tty")
    p.add_argument("--params-json", default=None, metavar="FILE|JSON",
                   help="stage parameters to change, a file or the object itself: {\"friction.Fc\": 1.41} (a campaign's unit)")
    p.add_argument("--exit-with-parent", nargs="?", type=int, const=0, default=None, metavar="PID",
                   help="end when the process that started plant-sim ends (however it ends, SIGKILL too); "
                        "its PID, if given, also catches a parent that ended while plant-sim was starting")
    return p


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_POLL_S = 0.5


def exit_with_parent(stop: threading.Event, parent: int = 0) -> None:
    """Set `stop` once our parent process (pid `parent`, or whichever we have now) has
    gone. Linux sends SIGUSR1 when the thread that started us ends (prctl
    PR_SET_PDEATHSIG); that thread may end while its process lives on, so what counts is
    getppid() changing, which a watcher thread also polls (the fallback where prctl is
    missing)."""
    parent = parent or os.getppid()

    def check(*_):
        if os.getppid() != parent:
            print(f"plant-sim: the process that started it (pid {parent}) has ended: stopping",
                  file=sys.stderr, flush=True)
            stop.set()

    signal.signal(signal.SIGUSR1, check)  # before prctl: SIGUSR1's default action would kill us
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGUSR1), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watcher alone, then

    check()  # it may have gone before the signal was asked for

    def watch():
        while not stop.wait(PARENT_POLL_S):
            check()

    threading.Thread(target=watch, name="parent watch", daemon=True).start()


def _transport(args):
    if args.transport == "slcan":
        return SlcanTransport(args.slcan_ports)
    import can

    channel = args.channel or ("vcan0" if args.transport == "socketcan" else "plant-sim")
    return BusTransport(can.Bus(interface=args.transport, channel=channel), channel)


def _checked(args: argparse.Namespace) -> StageParams | None:
    """The stage parameters the arguments give; ValueError says what cannot be used."""
    parse_speed(args.speed)
    if not 0.0 <= args.drop_rate < 1.0:
        raise ValueError("--drop-rate must be in [0, 1)")
    if args.slcan_ports < 1:
        raise ValueError("--slcan-ports must be at least 1")
    params = load_params_json(args.params_json) if args.params_json else None
    if args.stage == "stepper" and params is not None:
        raise ValueError("--params-json changes the dc stage's parameters; the stepper stage has none to change")
    return params


def check_arguments(argv: list[str]) -> str | None:
    """Why plant-sim would refuse these arguments (one line), or None: for whoever starts it."""
    try:
        _checked(_parser(checking=True).parse_args(argv))
    except ValueError as err:
        return str(err).splitlines()[0]
    return None


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        params = _checked(args)
    except ValueError as err:
        raise SystemExit(f"plant-sim: {err}") from None
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    if args.exit_with_parent is not None:
        exit_with_parent(stop, args.exit_with_parent)

    if args.stage == "stepper":
        stage: AnyStage
        stage, version = StepperStage(seed=args.seed), STEPPER_PARAMS_VERSION
    else:
        stage, version = Stage(seed=args.seed, params=params), PARAMS_VERSION
    transport = _transport(args)
    if args.drop_rate:
        transport = LossyTransport(transport, args.drop_rate, args.seed)
    telemetry = TelemetryPort(stage.axis_names) if args.telemetry else None
    server = Server(stage, transport, speed=args.speed, idle_speed=args.idle_speed, telemetry=telemetry)
    endpoints = {"transport": args.transport, "can": transport.endpoints,
                 "telemetry": telemetry.path if telemetry else None, "stage": args.stage, "seed": args.seed, "speed": args.speed,
                 "drop_rate": args.drop_rate, "pid": os.getpid(), "params_version": version,
                 "soft_limit_m": stage.params.travel.soft_limit}
    print(json.dumps(endpoints), flush=True)
    try:
        server.serve(stop)
    except Exception:  # at once, its ports open to the end: whoever started it sees a death, not a stop
        traceback.print_exc()
        sys.stderr.flush()
        os._exit(EXIT_CRASHED)
    finally:
        transport.close()
        if telemetry is not None:
            telemetry.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
