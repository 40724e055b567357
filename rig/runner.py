"""Run a plan once per controller against a station, writing the run directory as it goes;
resume an interrupted run; rebuild its summary and report."""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import hashlib
import json
import numbers
import os
import subprocess
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import can

from drivers import CommandRejected, StageError, TargetOutOfRange, TelemetryReader
from drivers.protocol import CONTROLLERS, ErrorCode
from test_plans import TOLERANCE_UM, TS, KeptRowDiffers, PlanContext, PlanError, call_hook, find_plan, stage_of
from test_plans.options import OptionError, gains, parse_options, send_settings

from .connection import Connection
from .errors import (BeyondTravel, RecordingFailed, RigError, RunDirectoryError, RunError, SettingRefused,
                     SimulatorNotStarted, StationError, StationUnreachable, WrongStage, failed_write)
from .figures import draw_figures
from .html_report import write_html_report
from .landing_trace import LandingTrace
from .paper import measurements_of, overall_paper_verdict, paper_verdict, spec_verdict
from .report import printable, write_report
from .results import (LOCK_NAME, ResultsFile, RunFolderLock, json_problem, jsonable, put_in_controller_order, read_json,
                      read_results, replay_differs, row_problem, rows_digests, write_json)
from .simulator import simulated_params_version
from .station import Station

AXES = ("X", "Y")
DIGEST_NAME = "run.sha256"
SEED_RANGE = (0, 2**32 - 1)


@dataclass
class RunSpec:
    """What run.json holds: enough to resume or report the run."""

    plan: str
    controllers: list[str]
    seed: int = 0
    options: dict = field(default_factory=dict)
    station: dict = field(default_factory=dict)
    created: str = ""  # ISO date-time the run was started (to the microsecond: it tells a copy from a rerun)
    version: str = ""  # of stagerig
    git_revision: str = ""  # of the checkout it ran from, if any ("+dirty" when it had changes)

    WHAT = ("plan", "controllers", "seed", "options", "station")  # what makes two runs the same run

    @classmethod
    def load(cls, directory: Path) -> RunSpec:
        """run.json, checked as strictly as the command line was: RunDirectoryError if it cannot be trusted."""
        path = Path(directory) / "run.json"
        if not Path(directory).is_dir():
            raise RunDirectoryError(f"{directory} is not a folder")
        if not path.exists():
            raise RunDirectoryError(f"{directory} is not a run directory (no run.json)")
        data = read_json(path)
        missing = [k for k in cls.WHAT if k not in data]
        if missing:
            raise RunDirectoryError(f"{path} lacks {', '.join(missing)}")
        try:
            check_controllers(data["controllers"])
            check_seed(data["seed"])
            if not isinstance(data["plan"], str):
                raise OptionError("plan is not a name")
            if not isinstance(data["station"], dict):
                raise OptionError("station is not a table")
            if not isinstance(data["options"], dict):
                raise OptionError("options is not a table")
            options = plan_options(data["plan"], data["options"])
        except (OptionError, TypeError) as err:
            raise RunDirectoryError(f"{path}: {err}") from None
        spec = cls(plan=data["plan"], controllers=list(data["controllers"]), seed=data["seed"], options=options,
                   station=data["station"], created=str(data.get("created", "")), version=str(data.get("version", "")),
                   git_revision=str(data.get("git_revision", "")))
        digest_path = Path(directory) / DIGEST_NAME
        try:
            began = digest_path.read_text().strip()
        except FileNotFoundError:
            raise RunDirectoryError(f"{directory} has no {DIGEST_NAME} (the digest of run.json when the run began): "
                                    f"run.json cannot be trusted") from None
        except (OSError, UnicodeDecodeError) as err:
            raise RunDirectoryError(f"{digest_path} cannot be read: {err}") from None
        began, _, stamp = began.partition("\n")
        if not stamp.strip():  # an older rig's folder, or one cut to look like it: its extras.json unsealed
            raise RunDirectoryError(f"{digest_path} holds one digest where the rig writes two (of the spec and of all of "
                                    "run.json): cut short, or of a rig from before the seal; the folder cannot be trusted")
        if began != spec.digest():
            raise RunDirectoryError(f"{path}: run.json was changed after the run began (it no longer matches {DIGEST_NAME})")
        if stamp.strip() != spec.stamp_digest():
            raise RunDirectoryError(f"{path}: run.json's created, version or git_revision was changed after the run began "
                                    f"(it no longer matches {DIGEST_NAME})")
        return spec

    def save(self, directory: Path) -> None:
        """run.json and its digest, written once when the run begins."""
        (Path(directory) / DIGEST_NAME).write_text(self.digest() + "\n" + self.stamp_digest() + "\n")
        write_json(Path(directory) / "run.json", self.as_dict())

    def digest(self) -> str:
        """sha256 of what makes the run (WHAT), as run.json holds it."""
        what = json.dumps({k: getattr(self, k) for k in self.WHAT}, sort_keys=True, default=str)
        return hashlib.sha256(what.encode()).hexdigest()

    def stamp_digest(self) -> str:
        """sha256 of all that run.json holds, when and with what the run began included: this run, not
        another of the same plan, seed and options."""
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True, default=str).encode()).hexdigest()

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in (*self.WHAT, "created", "version", "git_revision")}

    def same_run(self, other: RunSpec) -> bool:
        def what(spec):
            return json.loads(json.dumps({k: getattr(spec, k) for k in self.WHAT}, default=str))
        return what(self) == what(other)

    def stamped(self) -> RunSpec:
        """This spec with the date-time, the rig's version and git revision of now."""
        return RunSpec(**{k: getattr(self, k) for k in self.WHAT}, created=dt.datetime.now().astimezone().isoformat(timespec="microseconds"),
                       version=_version(), git_revision=_git_revision())


def _version() -> str:
    try:
        return metadata.version("stagerig")
    except metadata.PackageNotFoundError:
        return ""


def _git_revision() -> str:
    top = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(top), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return ""
        dirty = subprocess.run(["git", "-C", str(top), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return head.stdout.strip() + ("+dirty" if dirty else "")


def check_controllers(controllers) -> None:
    if not isinstance(controllers, list) or not controllers:
        raise OptionError("no controller given: name one or more of " + ", ".join(CONTROLLERS))
    for c in controllers:
        if c not in CONTROLLERS:
            raise OptionError(f"controller {c!r} is not one of {', '.join(CONTROLLERS)}")
    if len(set(controllers)) != len(controllers):
        raise OptionError(f"a controller is named twice in {','.join(controllers)}")


def check_seed(seed) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int) or not SEED_RANGE[0] <= seed <= SEED_RANGE[1]:
        raise OptionError(f"seed must be an integer in {SEED_RANGE[0]}..{SEED_RANGE[1]}, not {seed!r}")


def check_stage(plan_name: str, controllers: list[str]) -> None:
    """OptionError when the plan cannot run on the kind of stage a controller belongs to (impulse,
    which drives OPEN_LOOP, on the stepper stage): refused before anything moves."""
    plan = find_plan(plan_name)
    for controller in controllers:
        if stage_of(controller) not in plan.stages:
            raise OptionError(f"plan {plan_name} runs on the {' or '.join(plan.stages)} stage only, not on the "
                              f"{stage_of(controller)} stage (controller {controller})")


def plan_options(plan_name: str, given: dict) -> dict:
    """The plan's options with `given` (text or typed values) checked against their types and ranges."""
    return parse_options(plan_name, find_plan(plan_name).options, given)


def claim_run_directory(out: Path | None, spec: RunSpec, root: Path = Path("runs")) -> tuple[Path, RunSpec, bool]:
    """The folder a new run writes to, with run.json in it: `out` if it is new or empty (or
    holds a run of this same spec, which is then continued), else a fresh runs/<time>-<plan>/.
    Returns (folder, the spec to run, whether the folder was empty before)."""
    if out is None:
        directory = new_run_directory(root, spec.plan)
    else:
        directory = Path(out)
        if directory.exists() and not directory.is_dir():
            raise RunDirectoryError(f"--out {directory} is a file, not a folder")
        if directory.exists() and not (directory / "run.json").exists() \
                and any(p.name != LOCK_NAME for p in directory.iterdir()):
            raise RunDirectoryError(f"--out {directory} is not empty and holds no run: choose a new or empty folder")
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            if failed_write(err):
                raise  # a full or read-only disk: the machine's (exit 3)
            raise RunDirectoryError(f"cannot make the run folder {directory}: {err.strerror or err}") from None
    with RunFolderLock(directory):  # another rig claiming the same --out waits its turn or is refused
        if (directory / "run.json").exists():
            held = check_run_directory(directory)
            if not held.same_run(spec):
                raise RunDirectoryError(f"{directory} already holds another run ({held.plan}, seed {held.seed}): "
                                        f"continue it with `rig resume {directory}` or choose another --out")
            return directory, held, False
        if any(p.name != LOCK_NAME for p in directory.iterdir()):
            raise RunDirectoryError(f"--out {directory} is not empty and holds no run: choose a new or empty folder")
        return directory, _save_stamped(spec, directory), True


def _save_stamped(spec: RunSpec, directory: Path) -> RunSpec:
    spec = spec.stamped()
    try:
        spec.save(directory)
    except OSError as err:
        for name in (DIGEST_NAME, "run.json", "run.json.tmp"):  # half a spec would make the folder no one's
            with contextlib.suppress(OSError):
                (directory / name).unlink(missing_ok=True)
        if failed_write(err):
            raise  # a full or read-only disk: the machine's (exit 3)
        raise RunDirectoryError(f"cannot write in the run folder {directory}: {err.strerror or err}") from None
    return spec


def discard_unused(directory: Path, remove_folder: bool) -> bool:
    """After a run that never got going (the station could not be reached): remove what it wrote,
    if nothing was measured. Returns whether it did."""
    directory = Path(directory)
    try:
        if len(read_results(directory)) or (directory / "extras.json").exists():
            return False
    except RunDirectoryError:
        return False
    for path in directory.iterdir():
        if path.is_file():
            path.unlink()
    if remove_folder and not any(directory.iterdir()):
        directory.rmdir()
    return True


def run(spec: RunSpec, station: Station, directory: Path, rerun: str = "save", rerun_url: str | None = None,
        progress: Callable[[int, int], None] = lambda done, total: None, jobs: int | None = None) -> dict:
    """Run (or continue) the plan for every controller; returns the summary. `jobs`: how many
    controllers run side by side, each on a simulated stage of its own (default: one per core);
    a station's stage runs them one after the other."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    with RunFolderLock(directory):  # held to the end: a second rig in this folder is refused (exit 2)
        if not (directory / "run.json").exists():
            spec.save(directory)
        previous = read_results(directory)
        # measured in before, or begun to (a session killed before its first row leaves results.csv's header)
        resumed = (directory / "extras.json").exists() or (directory / "results.csv").exists()
        plan = find_plan(spec.plan)
        extras = read_extras(directory, spec)
        if station.simulated:  # before anything starts: a finished folder starts no stage to ask
            _same_params(directory, extras, simulated_params_version(station.simulated_stage))
        extras.pop("_aborted", None)  # going on again
        _forget_cut_controllers(extras, previous)
        session = {"started": dt.datetime.now().astimezone().isoformat(timespec="seconds"), "version": _version(),
                   "git_revision": _git_revision()}
        if resumed and any(c not in extras for c in spec.controllers):  # what measured the rest (run.json: what began it)
            extras.setdefault("_sessions", []).append(session)
            write_extras(directory, spec, extras)  # now: a session killed hard has still measured its rows
        try:
            return _run(spec, station, directory, rerun, rerun_url, progress, plan, extras, previous, jobs)
        except BaseException as err:
            if session in extras.get("_sessions", []) and _measured_nothing(directory, previous):
                extras["_sessions"].remove(session)  # it measured nothing: no session of the run's
                if not extras["_sessions"]:
                    del extras["_sessions"]
                try:
                    write_extras(directory, spec, extras)
                except Exception:
                    pass  # the run's own error is the one to report
            _record_abort(directory, spec, extras, err)
            raise


def _same_params(directory: Path, extras: dict, version: str | None) -> None:
    """RunDirectoryError if the folder was measured on other simulated-stage parameters than `version`."""
    if extras.get("_params_version") not in (None, version):
        raise RunDirectoryError(f"{directory} was measured on simulated-stage parameters {extras['_params_version']}, "
                                f"this stagerig simulates {version}: its rows and new ones would not be of one "
                                "stage (start a new run)")


def _measured_nothing(directory: Path, previous) -> bool:
    try:
        return len(read_results(directory)) == len(previous)
    except RigError:
        return False


def side_by_side(station: Station, controllers: int, jobs: int | None = None) -> int:
    """How many controllers run at once: each needs a stage of its own, so only on the rig's
    simulated stage (a fresh plant-sim per controller); at most one per core unless told."""
    if not station.simulated:
        return 1
    return max(1, min(controllers, jobs or len(os.sched_getaffinity(0))))


def _forget_cut_controllers(extras: dict, rows) -> None:
    """A controller that finished with more rows than results.csv now holds (its file was cut
    short) is not finished: its missing targets are measured again."""
    for controller in [c for c in extras if c in CONTROLLERS]:
        if _rows_of(rows, controller) < extras.get("_rows", {}).get(controller, 0):
            del extras[controller]


def _rows_of(rows, controller: str) -> int:
    return int((rows["controller"] == controller).sum())


def _run(spec, station, directory, rerun, rerun_url, progress, plan, extras, previous, jobs) -> dict:
    per_controller = plan.total_steps(spec.options)
    total = per_controller * len(spec.controllers)
    started = time.monotonic()
    wall_before = float(extras.get("_wall_time_s", 0.0))
    from .recording import RunRecording  # here: rerun takes seconds to import, and bad usage needs none of it

    tolerance_um = float(spec.options.get("tolerance_um", TOLERANCE_UM))  # the band the recording marks
    todo = [c for c in spec.controllers if c not in extras]  # the rest finished before an interruption
    finished = per_controller * (len(spec.controllers) - len(todo))
    shared = threading.Lock()  # the counts and extras, when controllers run side by side
    with RunRecording(rerun, directory, spec.plan, url=rerun_url, tolerance_um=tolerance_um) as recording:
        with ResultsFile(directory / "results.csv") as results:
            for row in previous.to_dict("records"):  # a resume: the new run.rrd holds every row so far
                _log_target(recording, row)
            if len(todo) < len(spec.controllers):
                progress(finished, total)

            def run_controller(controller: str, connected: Callable[[Connection], None]) -> None:
                mine = previous[previous["controller"] == controller]
                kept = {(row["axis"], int(row["index"])): row for row in mine.to_dict("records")}
                done = {key: int(round(row["settle_time_s"] / TS)) if row["settle_time_s"] >= 0 else 0  # (none given: 0)
                        for key, row in kept.items()}
                rows = len(mine)
                recorded = set(done)
                refused: list[Exception] = []  # raised again after run(), should the plan catch it

                def record(row: dict) -> None:
                    nonlocal rows
                    if isinstance(row, dict) and (row.get("axis"), row.get("index")) in kept:  # a replayed target
                        differs = replay_differs(row, kept[(row["axis"], row["index"])])
                        if differs:
                            refused.append(RunDirectoryError(
                                f"{directory}: {controller} {row['axis']} target {row['index']} replayed gives {differs}: "
                                "its rows were measured on another stage (seed, parameters or model) than this one; "
                                "nothing was added (start a new run)"))
                            raise refused[0]
                        return
                    # checked before it is written: results.csv holds only rows the rig can read back (and resume)
                    why = row_problem(row, spec.plan, controller, AXES, recorded)
                    if why:
                        refused.append(PlanError(f"plan {spec.plan}: it recorded a row the rig cannot keep ({why}); "
                                                 f"the row was not written"))
                        raise refused[0]
                    recorded.add((row["axis"], int(row["index"])))
                    results.append(row)
                    rows += 1
                    _log_target(recording, row)

                def advance(n: int) -> None:
                    nonlocal finished
                    with shared:
                        finished += n
                        progress(finished, total)

                with contextlib.ExitStack() as stack:
                    conn = _connect(stack, station, spec.seed, directory, controller, recording,
                                    telemetry_file=bool(spec.options.get("telemetry_file", 0)))
                    connected(conn)
                    if conn.simulator:  # the simulated stage says which parameters it runs on
                        version = conn.simulator.endpoints.get("params_version")
                        with shared:
                            if len(previous):
                                _same_params(directory, extras, version)
                            extras["_params_version"] = version
                    if len(mine) and not conn.deterministic:  # kept as results.csv holds them: said in the summary
                        with shared:
                            taken = extras.setdefault("_unchecked", {})
                            taken[controller] = max(int(taken.get(controller, 0)), len(mine))
                    _send_settings(conn, controller, spec.options)
                    client = LandingTrace(conn.client, int(spec.options.get("landing_trace", 0)),  # sets the rates
                                          int(spec.options["telemetry_divider"]))
                    ctx = PlanContext(client=client, reference=client.reference(conn.reference), controller=controller,
                                      seed=spec.seed, options=spec.options, record_target=record, advance=advance,
                                      done=done, kept_targets={key: row["target_mm"] for key, row in kept.items()},
                                      trace=conn.telemetry.between if conn.telemetry else None,
                                      replay=conn.deterministic)
                    try:
                        extra = _run_plan(plan, ctx, conn)
                    except TargetOutOfRange as err:
                        raise BeyondTravel(f"{err}: the plan's targets do not fit this stage's travel (its options, "
                                           "or the station's soft limit)") from None
                    except KeptRowDiffers as err:
                        raise RunDirectoryError(f"{directory}: {controller} {err}: its rows are not this run's (another "
                                                "plan, seed or options): the resume stopped there (start a new run)") from None
                    if refused:
                        _stop_quietly(conn)
                        raise refused[0]
                    heard = dataclasses.asdict(conn.telemetry.counters) if isinstance(conn.telemetry, TelemetryReader) else None
                with shared:
                    extras[controller] = extra
                    extras.setdefault("_rows", {})[controller] = rows
                    extras.setdefault("_rows_sha256", {})[controller] = rows_digests(directory).get(controller, "")
                    if heard is not None:  # a resumed controller's sessions add up
                        before = extras.setdefault("_telemetry", {}).get(controller, {})
                        extras["_telemetry"][controller] = {k: int(v) + int(before.get(k, 0)) for k, v in heard.items()}
                    extras["_wall_time_s"] = wall_before + time.monotonic() - started
                    write_extras(directory, spec, extras)

            jobs = side_by_side(station, len(todo), jobs)
            if jobs == 1:
                for controller in todo:
                    run_controller(controller, lambda conn: None)
            else:
                SideBySide(jobs).run(todo, run_controller)
        put_in_controller_order(directory / "results.csv", spec.controllers)
        summary = summarize(directory, spec, extras)
        _log_results(recording, directory, summary)
    return summary


class SideBySide:
    """Controllers run at once, each in a thread of its own on a simulated stage of its own,
    at most `jobs` at a time. Each starts its stage once the one before has started (so the run's
    plant-sim.log lists them in controller order). The first to fail, or Ctrl-C / SIGTERM in the
    main thread, stops the others (their buses are shut down, which wakes whatever they wait on);
    that first error is raised once every thread has ended (not the others' errors it caused)."""

    def __init__(self, jobs: int):
        self.jobs = jobs
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._live: list[Connection] = []
        self._first: BaseException | None = None

    def run(self, controllers: list[str], run_controller: Callable[[str, Callable[[Connection], None]], None]) -> None:
        turns = [threading.Event() for _ in controllers]  # set once controller i's stage has started (or failed to)

        def work(i: int, controller: str) -> None:
            try:
                while i and not turns[i - 1].wait(0.1):
                    if self._stopping.is_set():
                        return
                if not self._stopping.is_set():
                    run_controller(controller, lambda conn: self._connected(conn, turns[i]))
            except BaseException as err:
                self._stop(err)
            finally:
                turns[i].set()

        with ThreadPoolExecutor(max_workers=self.jobs, thread_name_prefix="controller") as pool:
            futures = [pool.submit(work, i, c) for i, c in enumerate(controllers)]
            try:
                while wait(futures, timeout=0.2).not_done:
                    pass
            except BaseException as err:  # Ctrl-C or SIGTERM: stop every controller, then say so
                self._stop(err, first=True)
                raise
        if self._first is not None:
            raise self._first

    def _connected(self, conn: Connection, turn: threading.Event) -> None:
        with self._lock:
            self._live.append(conn)
            stopping = self._stopping.is_set()
        turn.set()
        if stopping:  # it started as the others stopped
            conn.client.bus.shutdown()

    def _stop(self, err: BaseException, first: bool = False) -> None:
        with self._lock:
            if self._first is None or first:
                self._first = err
            self._stopping.set()
            live = list(self._live)
        for conn in live:
            with contextlib.suppress(Exception):
                conn.client.bus.shutdown()


def _run_plan(plan, ctx: PlanContext, conn: Connection) -> dict:
    """plan.run(ctx), and what it returned for extras.json. The stage's and the rig's errors
    pass as they are; anything else the plan's own code raised (sys.exit() too: a plan does not
    end the rig) is PlanError, one line naming the plan and what it did, after the stage is stopped."""
    try:
        extra = plan.run(ctx)
    except KeyboardInterrupt:
        _stop_quietly(conn)
        raise
    except (StageError, RigError, can.CanError):
        raise
    except KeptRowDiffers:  # (the runner says what it means for the run folder)
        _stop_quietly(conn)
        raise
    except OptionError:  # a row it recorded was refused (PlanError), or what it measured shows an option unfit
        _stop_quietly(conn)
        raise
    except OSError as err:
        _stop_quietly(conn)
        if failed_write(err) is None:
            raise PlanError(f"plan {plan.name}: its run failed ({type(err).__name__}: {err})") from None
        raise  # a full disk under the CAN trace the client writes as it sends: the machine's, not the plan's
    except SystemExit as err:
        _stop_quietly(conn)
        raise PlanError(f"plan {plan.name}: its run called sys.exit({err.code!r}), which would end the rig") from None
    except Exception as err:
        _stop_quietly(conn)
        why = str(err).splitlines()[0] if str(err) else ""
        raise PlanError(f"plan {plan.name}: its run failed ({type(err).__name__}{': ' + why if why else ''})") from None
    problem = json_problem(extra)
    if problem is None and "stage_ticks" in extra and (isinstance(extra["stage_ticks"], bool) or
                                                       not isinstance(extra["stage_ticks"], numbers.Integral)):
        problem = f"stage_ticks {extra['stage_ticks']!r} is not a whole number"
    if problem:
        raise PlanError(f"plan {plan.name}: its run returned what extras.json cannot keep ({problem})")
    return extra


SETTING_COMMANDS = {"SMC_PARAM": "smc", "PID_PARAM": "pid", "PROFILE": "profile"}  # the frames send_settings sends


def _refused_setting(err: CommandRejected) -> str:
    """What the stage refused, in `-o` words, with the NACK: "smc.p1=-1 (SMC_PARAM X: NACK BAD_PARAMETER)"."""
    fields, group = err.fields, SETTING_COMMANDS[err.command]
    if err.command == "PROFILE" and {"accel", "vmax"} <= set(fields):
        setting = f"profile.accel={fields['accel']:g} with profile.vmax={fields['vmax']:g}"
    elif "param" in fields and "value" in fields:
        setting = f"{group}.{fields['param']}={fields['value']:g}"
    else:
        setting = f"its {group} settings"
    axis = fields.get("axis")
    on = f" {AXES[axis]}" if isinstance(axis, int) and 0 <= axis < len(AXES) else ""
    return f"{setting} ({err.command}{on}: NACK {getattr(err.code, 'name', err.code)})"


def _send_settings(conn: Connection, controller: str, options: dict) -> None:
    """The controller, gains and profile; WrongStage when the stage refuses the controller itself
    (a hand-started plant-sim --stage stepper behind a DC station, say), SettingRefused when it
    refuses a gain or the profile as out of its range (a real stage's may be narrower than the
    protocol's, which -o is checked against): nothing was measured, and a resume would send the same."""
    try:
        send_settings(conn.client, AXES, controller, options)
    except CommandRejected as err:
        if err.command in SETTING_COMMANDS and err.code == ErrorCode.BAD_PARAMETER:
            raise SettingRefused(f"the stage on {conn.station.name} refused the run's setting {_refused_setting(err)}: "
                                 f"out of the range it takes; start a new run with a value it takes (-o, or the "
                                 f"station file's [controller])") from None
        if err.command != "CONTROLLER" or err.code != ErrorCode.BAD_PARAMETER:
            raise
        if stage_of(controller) == "dc":
            what = "it runs open loop, as the stepper stage does: run it with --controller stepper"
        else:
            what = "it is a closed-loop DC stage: run it with --controller pid, smc or smc-ft"
        raise WrongStage(f"the stage on {conn.station.name} refused controller {controller}: {what}") from None


def _connect(stack: contextlib.ExitStack, station: Station, seed: int, directory: Path, controller: str,
             recording, telemetry_file: bool = False) -> Connection:
    """Open the connection; a CAN adapter or telemetry port that is not there is StationUnreachable."""
    try:
        return stack.enter_context(Connection(station, seed, directory, controller, recording,
                                              telemetry_file=telemetry_file))
    except (can.CanError, OSError) as err:
        where = f"CAN {station.can}, telemetry {station.telemetry_port}" if not station.simulated \
            else f"the simulated stage for {controller}"
        raise StationUnreachable(f"cannot reach the stage ({where}): "
                                 f"{str(err).splitlines()[0] if str(err) else type(err).__name__}") from None


SEAL = ("_run", "_created", "_digest")  # extras.json's: the digest of the run it is of (run.json's), when that run
# began (another run of the same spec is another run), and the digest of its own content


def _extras_digest(extras: dict) -> str:
    text = json.dumps({k: v for k, v in extras.items() if k != "_digest"}, sort_keys=True, default=jsonable)
    return hashlib.sha256(text.encode()).hexdigest()


def write_extras(directory: Path, spec: RunSpec, extras: dict) -> None:
    """extras.json, sealed: bound to its run and to its content, so that a copy from another run or
    a hand-edited measurement is seen when it is read."""
    sealed = {k: v for k, v in extras.items() if k not in SEAL} | {"_run": spec.digest(), "_created": spec.created}
    write_json(Path(directory) / "extras.json", sealed | {"_digest": _extras_digest(sealed)})


def read_extras(directory: Path, spec: RunSpec | None = None) -> dict:
    """extras.json: per finished controller what run() returned, and the run's own _keys; its seal
    checked when `spec` is given (the rig seals every extras.json it writes: one without is refused)."""
    path = Path(directory) / "extras.json"
    if not path.exists():
        return {}
    extras = read_json(path)
    if spec is not None and not all(key in extras for key in SEAL):
        raise RunDirectoryError(f"{path} has lost its seal (the rig seals every extras.json it writes): its "
                                "measurements cannot be trusted")
    if "_digest" in extras and extras["_digest"] != _extras_digest(extras):
        raise RunDirectoryError(f"{path} was changed after the rig wrote it: its measurements cannot be trusted")
    if spec is not None and "_run" in extras and extras["_run"] != spec.digest():
        raise RunDirectoryError(f"{path} is another run's (its run.json differs from this folder's): "
                                "its measurements are not this run's")
    if spec is not None and "_created" in extras and extras["_created"] != spec.created:
        raise RunDirectoryError(f"{path} is another run's (one begun {printable(extras['_created'])}, this folder's run began "
                                f"{spec.created}): its measurements are not this run's")
    for key in SEAL:
        extras.pop(key, None)
    for key, value in extras.items():
        kind = {"_wall_time_s": (int, float), "_aborted": (dict,), "_rows": (dict,), "_rows_sha256": (dict,), "_params_version": (str,),
                "_telemetry": (dict,), "_sessions": (list,), "_unchecked": (dict,)}.get(
            key, (dict,) if key in CONTROLLERS else None)
        if kind is None or not isinstance(value, kind) or isinstance(value, bool):
            raise RunDirectoryError(f"{path}: {key!r} is not what the rig writes there")
    counts = extras.get("_rows", {})
    if any(c not in CONTROLLERS or isinstance(n, bool) or not isinstance(n, int) or n < 0 for c, n in counts.items()):
        raise RunDirectoryError(f"{path}: '_rows' is not what the rig writes there")
    if any(c not in CONTROLLERS or isinstance(n, bool) or not isinstance(n, int) or n < 0
           for c, n in extras.get("_unchecked", {}).items()):
        raise RunDirectoryError(f"{path}: '_unchecked' is not what the rig writes there")
    if any(c not in CONTROLLERS or not isinstance(d, str) for c, d in extras.get("_rows_sha256", {}).items()):
        raise RunDirectoryError(f"{path}: '_rows_sha256' is not what the rig writes there")
    return extras


def check_run_directory(directory: Path) -> RunSpec:
    """Everything resume and report read, read once before they start: RunDirectoryError if untrustworthy."""
    spec = RunSpec.load(directory)
    score(directory, spec)  # reads extras.json and results.csv, and scores what is finished
    check_rows_named(directory, spec, read_results(directory))
    return spec


def check_rows_named(directory: Path, spec: RunSpec, rows) -> None:
    """RunDirectoryError if results.csv holds rows of a plan or controller that run.json does not name."""
    stray = set(rows["plan"]) - {spec.plan} or set(rows["controller"]) - set(spec.controllers)
    if stray:
        raise RunDirectoryError(f"{Path(directory) / 'results.csv'} holds rows of {', '.join(sorted(stray))}, "
                                f"which run.json does not name")


NOTHING_MEASURED = (StationUnreachable, WrongStage, SettingRefused, RecordingFailed, SimulatorNotStarted,  # before any target
                    BeyondTravel, StationError)


def _record_abort(directory: Path, spec: RunSpec, extras: dict, err: BaseException) -> None:
    """The run stopped before the end: say so in extras.json and the summary (whatever it was)."""
    reason = (str(err) or "interrupted") if isinstance(err, KeyboardInterrupt) else f"{type(err).__name__}: {err}"
    reason = reason.splitlines()[0]
    if isinstance(err, NOTHING_MEASURED) and not len(read_results(directory)) \
            and not any(key in CONTROLLERS for key in extras):  # (its _params_version is no measurement)
        return  # nothing measured: the caller discards the folder
    extras["_aborted"] = {"reason": reason, "at": dt.datetime.now().astimezone().isoformat(timespec="seconds")}
    try:
        write_extras(directory, spec, extras)
        summarize(directory, spec, extras)
    except Exception:
        pass  # the run's own error is the one to report


def _log_target(recording, row: dict) -> None:
    recording.log_target(controller=row["controller"], axis=row["axis"], index=int(row["index"]),
                         target_m=row["target_mm"] * 1e-3, error_um=row["error_um"], tick=int(row["tick"]))


def _stop_quietly(conn: Connection) -> None:
    """Ctrl-C: leave the stage at rest before letting go of it."""
    try:
        conn.client.stop()
    except Exception:
        pass


def summarize(directory: Path, spec: RunSpec, extras: dict | None = None) -> dict:
    """summary.json and report.md from results.csv and extras.json (all that a run leaves)."""
    summary = score(directory, spec, extras)
    write_json(Path(directory) / "summary.json", summary)
    figures = draw_figures(directory, summary, find_plan(spec.plan))
    write_report(directory, summary, {name: drawn.caption for name, drawn in figures.items()})
    write_html_report(directory, summary, figures)
    return summary


def _check_targets(directory: Path, spec: RunSpec, plan, rows) -> None:
    """RunDirectoryError if a row's target is not the one the plan sets there with the run's options
    and seed (results.csv copied from another run, say)."""
    expected = call_hook(plan, "target_of", lambda: plan.target_of(spec.options, spec.seed))
    if not expected or not len(rows):
        return
    for axis, index, target_mm in zip(rows["axis"], rows["index"], rows["target_mm"]):
        want = expected.get((axis, int(index)))
        if want is None or round(want * 1e3, 6) != round(float(target_mm), 6):
            there = "no such target" if want is None else f"{want * 1e3:.6f} mm there"
            raise RunDirectoryError(f"{Path(directory) / 'results.csv'}: {axis} target {int(index)} is {float(target_mm):.6f} "
                                    f"mm, and plan {spec.plan} with seed {spec.seed} and the run's options has {there}: "
                                    "the rows are another run's")


def _check_pass(directory: Path, spec: RunSpec, rows) -> None:
    """RunDirectoryError if a row's pass is not what its error_um and the run's tolerance give (a
    hand edit): the verdict is scored from error_um, and results.csv handed on must say the same."""
    tolerance = float(spec.options.get("tolerance_um", TOLERANCE_UM))
    size = rows["error_um"].abs()
    said = rows["pass"].astype(bool)
    wrong = said != (size <= tolerance)  # (a row's pass is judged on its error_um as written)
    if wrong.any():
        row = rows[wrong].iloc[0]
        raise RunDirectoryError(f"{Path(directory) / 'results.csv'} line {int(rows.index[wrong.to_numpy().argmax()]) + 2}: "
                                f"pass is {row['pass']} for error_um {row['error_um']} with tolerance_um {tolerance:g}: "
                                "the row was changed")


def score(directory: Path, spec: RunSpec, extras: dict | None = None) -> dict:
    """The run's summary (outcome, verdicts, measurements) from what its folder holds."""
    directory = Path(directory)
    if extras is None:
        extras = read_extras(directory, spec)
    plan = find_plan(spec.plan)
    rows = read_results(directory)
    _check_targets(directory, spec, plan, rows)
    _check_pass(directory, spec, rows)
    controllers, measurements, verdicts, paper_verdicts = {}, {}, {}, {}
    digests = rows_digests(directory) if extras.get("_rows_sha256") else {}
    stage_ticks: int | None = 0
    for controller in spec.controllers:
        if controller not in extras:
            continue
        mine = rows[rows["controller"] == controller]
        if len(mine) < extras.get("_rows", {}).get(controller, 0):
            continue  # it finished with more rows than results.csv now holds: not finished (resume measures the rest)
        sealed = extras.get("_rows_sha256", {}).get(controller)
        if sealed is None:
            raise RunDirectoryError(f"{directory / 'extras.json'}: {controller} finished, but the digest of the rows it "
                                    "finished with is not there (the rig writes it): its rows cannot be trusted")
        if sealed != digests.get(controller, ""):
            raise RunDirectoryError(f"{directory / 'results.csv'}: the {controller} rows are not the ones it finished "
                                    "with (extras.json holds their digest): the rows are another run's, or were edited")
        try:
            controllers[controller] = plan.summarize(mine, extras[controller], spec.options)
            found = measurements_of(plan, controller, controllers[controller], spec.options)
            ticks = extras[controller].get("stage_ticks")  # a plan of one's own may not count them
            stage_ticks = stage_ticks + int(ticks) if stage_ticks is not None and ticks is not None else None
        except PlanError:
            raise
        except (KeyError, TypeError, ValueError) as err:
            raise RunDirectoryError(f"{directory / 'extras.json'}: plan {spec.plan} cannot score the {controller} entry "
                                    f"({err!r}): the file was damaged or edited, or the plan's summarize has a bug") from None
        measurements[controller] = [m.as_dict() for m in found]
        verdicts[controller] = spec_verdict(found)  # the spec limits (a plan that scored none has not passed)
        paper_verdicts[controller] = paper_verdict(found)
    complete = len(controllers) == len(spec.controllers)
    verdict = "pass" if complete and all(v == "pass" for v in verdicts.values()) else "fail"
    aborted = extras.get("_aborted")
    summary = {
        "plan": spec.plan,
        "outcome": verdict if complete else "aborted" if aborted else "incomplete",
        "verdict": verdict,  # pass only when complete and every limit held; see outcome for why not
        "complete": complete,
        "aborted": aborted["reason"] if aborted else None,
        "targets_recorded": {c: int((rows["controller"] == c).sum()) for c in spec.controllers},
        "stage_time_s": stage_ticks * TS if stage_ticks is not None else None,  # None: the plan does not say
        "wall_time_s": float(extras.get("_wall_time_s", 0.0)),
        "seed": spec.seed, "options": spec.options, "gains": gains(spec.options), "station": spec.station,
        "params_version": extras.get("_params_version"), "created": spec.created, "version": spec.version,
        "telemetry": extras.get("_telemetry", {}),  # per controller: the reader's counters (frames, frames_lost, ...)
        "resumed": extras.get("_sessions", []),  # each later session: when, and the software that measured on
        "unchecked_rows": extras.get("_unchecked", {}),  # per controller: rows a resume on a real stage took unchecked
        "git_revision": spec.git_revision,
        "controllers": controllers, "verdicts": verdicts, "measurements": measurements,
        # a verdict on the paper needs every controller: one from those that finished would read as the run's
        "paper_verdicts": paper_verdicts, "paper_verdict": overall_paper_verdict(paper_verdicts) if complete else "not compared",
        "paper_note": plan.paper_note(spec.options),
    }
    try:
        added = plan.extra_summary(controllers)
    except (KeyError, TypeError, ValueError) as err:
        raise RunDirectoryError(f"{directory / 'extras.json'}: plan {spec.plan} cannot make its summary ({err!r}): "
                                "the file was damaged or edited, or the plan's extra_summary has a bug") from None
    return summary | {k: v for k, v in added.items() if k not in summary}  # the plan adds keys, never replaces the rig's


def _log_results(recording, directory: Path, summary: dict) -> None:
    rows = read_results(directory)
    for (controller, axis), group in rows.groupby(["controller", "axis"]):
        recording.log_histogram(controller, axis, group["error_um"].to_numpy(dtype=float))
    recording.log_summary((directory / "report.md").read_text())


def new_run_directory(root: Path, plan: str) -> Path:
    """A new, empty root/<time>-<plan>[-n]/, made here: mkdir either makes it or fails, so
    two runs started in the same second never share one."""
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        Path(root).mkdir(parents=True, exist_ok=True)
        for n in range(1, 10_000):
            path = Path(root) / (f"{stamp}-{plan}" if n == 1 else f"{stamp}-{plan}-{n}")
            try:
                path.mkdir()
                return path
            except FileExistsError:
                continue
    except OSError as err:
        if failed_write(err):
            raise  # a full or read-only disk: the machine's (exit 3)
        raise RunDirectoryError(f"cannot make a run folder in {root}: {err.strerror or err}") from None
    raise RunDirectoryError(f"{root} has no free run folder name for {stamp}-{plan}")


def resume(directory: Path, station: Station | None = None, **kwargs) -> dict:
    spec = check_run_directory(directory)
    if station is None:
        station = Station() if spec.station.get("simulated", True) else None
        if station is None:
            raise RunDirectoryError("this run was on a real station: give its station file again (--station)")
    return run(spec, station, directory, **kwargs)


__all__ = ["RunDirectoryError", "RunError", "RunSpec", "StationUnreachable", "check_run_directory", "check_stage",
           "claim_run_directory", "discard_unused", "new_run_directory", "plan_options", "resume", "run", "score",
           "summarize"]
