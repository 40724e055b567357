"""Run a plan once per controller against a station, writing the run directory as it goes;
resume an interrupted run; rebuild its summary and report."""

from __future__ import annotations

import datetime as dt
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable


from plant_sim import PARAMS_VERSION
from test_plans import PLANS
from test_plans.base import TS, PlanContext

from .connection import Connection
from .recording import RunRecording
from .report import write_report
from .results import ResultsFile, read_json, read_results, write_json
from .station import Station

AXES = ("X", "Y")
TELEMETRY_DIVIDER = 490  # 20 Hz of stage time while a plan runs; plans raise it where they need to


class RunError(RuntimeError):
    pass


@dataclass
class RunSpec:
    """What run.json holds: enough to resume or report the run."""

    plan: str
    controllers: list[str]
    seed: int = 0
    options: dict = field(default_factory=dict)
    station: dict = field(default_factory=dict)
    created: str = ""

    @classmethod
    def load(cls, directory: Path) -> "RunSpec":
        path = Path(directory) / "run.json"
        if not path.exists():
            raise RunError(f"{directory} is not a run directory (no run.json)")
        data = read_json(path)
        return cls(**{k: data[k] for k in ("plan", "controllers", "seed", "options", "station", "created")})

    def save(self, directory: Path) -> None:
        write_json(Path(directory) / "run.json", self.__dict__ | {"params_version": PARAMS_VERSION})


def plan_options(plan_name: str, given: dict) -> dict:
    plan = PLANS[plan_name]
    unknown = set(given) - set(plan.defaults) - {"telemetry_divider"}
    if unknown:
        raise RunError(f"plan {plan_name} has no option {', '.join(sorted(unknown))}; it takes {', '.join(sorted(plan.defaults))}")
    return plan.defaults | {"telemetry_divider": TELEMETRY_DIVIDER} | given


def run(spec: RunSpec, station: Station, directory: Path, rerun: str = "save", rerun_url: str | None = None,
        progress: Callable[[int, int], None] = lambda done, total: None) -> dict:
    """Run (or continue) the plan for every controller; returns the summary."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if not (directory / "run.json").exists():
        spec.save(directory)
    plan = PLANS[spec.plan]
    extras_path = directory / "extras.json"
    extras = read_json(extras_path) if extras_path.exists() else {}
    previous = read_results(directory)
    per_controller = plan.total_steps(spec.options)
    total = per_controller * len(spec.controllers)
    finished = 0
    started = time.monotonic()
    wall_before = float(extras.get("_wall_time_s", 0.0))
    with RunRecording(rerun, directory, spec.plan, url=rerun_url) as recording, \
            ResultsFile(directory / "results.csv") as results:
        for controller in spec.controllers:
            if controller in extras:  # finished before an interruption
                finished += per_controller
                progress(finished, total)
                continue
            mine = previous[previous["controller"] == controller]
            done = {(axis, int(index)): int(round(settle / TS))
                    for axis, index, settle in zip(mine["axis"], mine["index"], mine["settle_time_s"])}

            def record(row: dict) -> None:
                results.append(row)
                recording.log_target(controller=controller, axis=row["axis"], index=int(row["index"]),
                                     target_m=row["target_mm"] * 1e-3, error_um=row["error_um"], tick=int(row["tick"]))

            def advance(n: int) -> None:
                nonlocal finished
                finished += n
                progress(finished, total)

            with Connection(station, spec.seed, directory, controller, recording) as conn:
                for axis in AXES:
                    conn.client.set_controller(axis, controller)
                conn.client.set_telemetry_rate(int(spec.options["telemetry_divider"]))
                ctx = PlanContext(client=conn.client, reference=conn.reference, controller=controller, seed=spec.seed,
                                  options=spec.options, record_target=record, advance=advance, done=done,
                                  trace=conn.tap.trace if conn.tap else None, replay=conn.deterministic)
                try:
                    extra = plan.run(ctx)
                except KeyboardInterrupt:
                    _stop_quietly(conn)
                    raise
            extras[controller] = extra
            extras["_wall_time_s"] = wall_before + time.monotonic() - started
            write_json(extras_path, extras)
        summary = summarize(directory, spec, extras)
        _log_results(recording, directory, summary)
    return summary


def _stop_quietly(conn: Connection) -> None:
    """Ctrl-C: leave the stage at rest before letting go of it."""
    try:
        conn.client.stop()
    except Exception:
        pass


def summarize(directory: Path, spec: RunSpec, extras: dict | None = None) -> dict:
    """summary.json and report.md from results.csv and extras.json (all that a run leaves)."""
    directory = Path(directory)
    if extras is None:
        path = directory / "extras.json"
        extras = read_json(path) if path.exists() else {}
    plan = PLANS[spec.plan]
    rows = read_results(directory)
    controllers, measurements, verdicts = {}, {}, {}
    stage_ticks = 0
    for controller in spec.controllers:
        if controller not in extras:
            continue
        mine = rows[rows["controller"] == controller]
        controllers[controller] = plan.summarize(mine, extras[controller])
        found = plan.measurements(controllers[controller], spec.options)
        measurements[controller] = [m.as_dict() for m in found]
        verdicts[controller] = "pass" if all(m.passed for m in found) else "fail"
        stage_ticks += int(extras[controller].get("stage_ticks", 0))
    complete = len(controllers) == len(spec.controllers)
    summary = {
        "plan": spec.plan,
        "verdict": "pass" if complete and all(v == "pass" for v in verdicts.values()) else "fail",
        "complete": complete,
        "stage_time_s": stage_ticks * TS,
        "wall_time_s": float(extras.get("_wall_time_s", 0.0)),
        "seed": spec.seed, "options": spec.options, "station": spec.station, "params_version": PARAMS_VERSION,
        "controllers": controllers, "verdicts": verdicts, "measurements": measurements,
    }
    if spec.plan == "tile-scan":
        cases = sorted({c for s in controllers.values() for c in s["case_times_s"]}, key=["I", "II", "III"].index)
        summary["cases"] = [{"case": c, "time_s": {k: s["case_times_s"][c] for k, s in controllers.items()}} for c in cases]
    if spec.plan == "impulse" and controllers:
        first = next(iter(controllers.values()))
        summary |= {k: first[k] for k in ("frictionless_final_um", "friction_final_um", "friction_peak_um")}
    write_json(directory / "summary.json", summary)
    write_report(directory, summary)
    return summary


def _log_results(recording: RunRecording, directory: Path, summary: dict) -> None:
    rows = read_results(directory)
    for (controller, axis), group in rows.groupby(["controller", "axis"]):
        recording.log_histogram(controller, axis, group["error_um"].to_numpy(dtype=float))
    recording.log_summary((directory / "report.md").read_text())


def new_run_directory(root: Path, plan: str) -> Path:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    path = Path(root) / f"{stamp}-{plan}"
    n = 1
    while path.exists():
        n += 1
        path = Path(root) / f"{stamp}-{plan}-{n}"
    return path


def resume(directory: Path, station: Station | None = None, **kwargs) -> dict:
    spec = RunSpec.load(directory)
    if station is None:
        station = Station() if spec.station.get("simulated", True) else None
        if station is None:
            raise RunError("this run was on a real station: give its station file again (--station)")
    return run(spec, station, directory, **kwargs)


__all__ = ["RunError", "RunSpec", "new_run_directory", "plan_options", "resume", "run", "summarize"]
