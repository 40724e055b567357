"""`rig campaign SPEC.toml`: the plans on many simulated units, on a Dask cluster.

A campaign asks whether a controller holds its limits on every unit we build: each unit
is the simulated stage with its parameters drawn within tolerance (docs/campaign.md).
Unit n is reproducible from (campaign seed, n) alone, so `rig run PLAN --unit SPEC.toml:N`
replays it over the bus.

    DIR/campaign.json                          the spec, for resume and the report
    DIR/targets/plan=P/controller=C/unit-N.parquet   every scored target, with the unit's parameters
    DIR/summary/plan=P/controller=C/unit-N.parquet   one row per task (its verdict, % within, worst error)
    DIR/report.html                            yield, distributions, sensitivity, worst units

Each task (unit x controller x plan) runs on the direct Stage API (plant_sim.bench.direct, no
bus) in a Dask worker; the client writes its files, atomically, as each one finishes, so
an interrupted campaign resumes where it was and a lost worker costs one task.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import json
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dask
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from distributed import Client, LocalCluster, WorkerPlugin, as_completed

from test_plans import TOLERANCE_UM, find_plan

from .errors import BadInput
from .results import read_json, write_json
from .station import read_toml

CONTROLLERS = ("pid", "smc", "smc-ft")
DISTRIBUTIONS = ("normal", "uniform", "tolerance")
AXES = ("X", "Y")
MAX_UNITS = 100_000  # units x grid points: a task file each, per plan and controller (days of work on a cluster)
SEED_MAX = 2**32 - 1  # the stage seed, as `rig run --seed`
# A campaign's defaults where they are not rig run's: no landing traced at a frame a tick (no one
# views a task's telemetry, and tracing them costs a unit ~15 %; fig11 and random score the same
# without). A spec's [plans.NAME] may set it; `rig run --unit` replays with the spec's options.
CAMPAIGN_OPTIONS = {"landing_trace": 0}


class CampaignError(BadInput):
    """A spec or campaign directory that cannot be used (exit code 2)."""


class TaskFailed(RuntimeError):
    """Tasks that raised after their retries (a bug, not a unit that failed its plan): exit code 3."""


# ---- the spec ---------------------------------------------------------------------
@dataclass(frozen=True)
class Vary:
    """How one parameter varies from unit to unit: a distribution or a grid."""

    name: str
    dist: str = "grid"  # normal | uniform | tolerance | grid
    mean: float = math.nan  # normal
    std: float = 0.0
    low: float = -math.inf  # uniform; for normal, clip here
    high: float = math.inf
    nominal: float = math.nan  # tolerance: nominal +- pct %, uniform (default: the stage's own value)
    pct: float = 0.0
    grid: tuple = ()

    def draw(self, rng: np.random.Generator) -> float:
        if self.dist == "normal":
            return float(np.clip(rng.normal(self.mean, self.std), self.low, self.high))
        if self.dist == "uniform":
            return float(rng.uniform(self.low, self.high))
        return float(self.nominal * (1.0 + rng.uniform(-1.0, 1.0) * self.pct / 100.0))  # tolerance


@dataclass(frozen=True)
class CampaignSpec:
    seed: int
    units: int
    controllers: tuple[str, ...]
    plans: dict  # plan -> its options (complete: the plan's defaults filled in)
    vary: tuple[Vary, ...] = ()
    required_yield: float = 1.0  # a controller passes when this share of units passes (1: every unit)
    retries: int = 2  # a task that raised is run again this often (a lost worker is Dask's to reschedule)
    source: str = ""  # the spec file, for the replay command

    @classmethod
    def load(cls, path: str | Path) -> CampaignSpec:
        return cls.from_dict(read_toml(Path(path), "campaign spec", CampaignError), source=str(path))

    @classmethod
    def from_dict(cls, data: dict, source: str = "") -> CampaignSpec:
        from test_plans.options import OptionError

        from .runner import RunError, plan_options  # not on the workers: it brings the bus and Rerun

        where = f"campaign spec {source or '(given)'}"
        known = {"seed", "units", "controllers", "plans", "vary", "required_yield", "retries", "name"}
        if set(data) - known:
            raise CampaignError(f"{where}: unknown key {', '.join(sorted(set(data) - known))}")
        seed = _integer(data, "seed", 0, 0, SEED_MAX, where)
        units = _integer(data, "units", 1, 1, MAX_UNITS, where)
        retries = _integer(data, "retries", 2, 0, 100, where)
        required = data.get("required_yield", 1.0)
        if not _is_number(required) or not 0.0 <= required <= 1.0:
            raise CampaignError(f"{where}: required_yield must be a number, 0 <= required_yield <= 1, not {required!r}")
        if not isinstance(data.get("name", ""), str):
            raise CampaignError(f"{where}: name must be a string, not {data['name']!r}")
        controllers = data.get("controllers", ["smc-ft"])
        if not isinstance(controllers, list) or not all(isinstance(c, str) for c in controllers):
            raise CampaignError(f"{where}: controllers must be a list of controller names, not {controllers!r}")
        for c in controllers:
            if c not in CONTROLLERS:
                raise CampaignError(f"{where}: controller {c!r} is not one of {', '.join(CONTROLLERS)}")
        _no_duplicates("controllers", controllers, where)
        controllers = tuple(controllers)
        plans_given = data.get("plans", {"fig11": {}})
        if isinstance(plans_given, list):
            if not all(isinstance(name, str) for name in plans_given):
                raise CampaignError(f"{where}: plans must be a list of plan names or tables [plans.NAME], not {plans_given!r}")
            _no_duplicates("plans", plans_given, where)
            plans_given = {name: {} for name in plans_given}
        if not isinstance(plans_given, dict):
            raise CampaignError(f"{where}: plans must be a list of plan names or tables [plans.NAME], not {plans_given!r}")
        plans = {}
        for name, options in plans_given.items():
            if not isinstance(options, dict):
                raise CampaignError(f"{where}: [plans.{name}] must be a table of the plan's options, not {options!r}")
            try:
                plans[name] = plan_options(name, CAMPAIGN_OPTIONS | dict(options))
            except (RunError, OptionError) as err:
                raise CampaignError(f"{where}: {err}") from None
        if not plans or not controllers:
            raise CampaignError(f"{where}: needs at least one plan and one controller")
        if not isinstance(data.get("vary", {}), dict):
            raise CampaignError(f"{where}: [vary] must be a table of stage parameters")
        vary = tuple(_vary(name, given, where) for name, given in sorted(data.get("vary", {}).items()))
        points = math.prod(len(v.grid) for v in vary if v.dist == "grid")
        if units > 1 and any(v.name == "seed" for v in vary) and not any(_can_differ(v) for v in vary):
            raise CampaignError(f"{where}: units = {units}, but the rod seed is a grid and no distribution draws "
                                "more than one value: the units of a grid point would be copies of one stage; "
                                "give units = 1, or drop seed from [vary] (a rod drawn per unit)")
        if units * points > MAX_UNITS:
            raise CampaignError(f"{where}: {units} units x {points} grid points is {units * points} units; "
                                f"a campaign has at most {MAX_UNITS}")
        return cls(seed, units, controllers, plans, vary, required, retries, source)

    def as_dict(self) -> dict:
        return {"seed": self.seed, "units": self.units, "controllers": list(self.controllers), "plans": self.plans,
                "vary": [dataclasses.asdict(v) | {"grid": list(v.grid)} for v in self.vary],
                "required_yield": self.required_yield, "retries": self.retries}

    @property
    def digest(self) -> str:
        """Names this campaign's tasks on a shared scheduler (same spec, same results)."""
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True, default=str).encode()).hexdigest()[:10]

    def _grids(self) -> list[Vary]:
        return [v for v in self.vary if v.dist == "grid"]

    def _grid_point(self, k: int) -> dict:
        """Point k of the product of the grids, in itertools.product's order (the last grid fastest)."""
        point = {}
        for v in reversed(self._grids()):
            k, i = divmod(k, len(v.grid))
            point[v.name] = v.grid[i]
        return dict(reversed(point.items()))

    @property
    def n_units(self) -> int:
        """`units` per point of the grid (the product of every grid), unit n at grid point n % points."""
        return self.units * math.prod(len(v.grid) for v in self._grids())

    def unit(self, n: int) -> dict:
        """Unit n's rod seed and varied parameters: {"seed": ..., "friction.Fc": ..., ...}."""
        if not 0 <= n < self.n_units:
            raise CampaignError(f"this campaign has units 0..{self.n_units - 1}, not {n}")
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(n,)))
        drawn = {v.name: v.draw(rng) for v in self.vary if v.dist != "grid"}  # in name order
        seed = int(rng.integers(2**31))
        out = {"seed": seed} | drawn | self._grid_point(n % (self.n_units // self.units))
        out["seed"] = int(out["seed"])
        return out

    def check_units(self) -> None:
        """Every unit's drawn parameters within their range (a normal distribution not clipped
        on both sides could leave it): CampaignError names the first unit that is not."""
        unbounded = [v for v in self.vary if v.dist == "normal" and not _within_range(v)]
        if not unbounded:
            return
        defaults = _defaults()
        for n in range(self.n_units):
            unit = self.unit(n)
            for v in unbounded:
                why = _out_of_range(v.name, unit[v.name], defaults)
                if why:
                    raise CampaignError(f"campaign spec {self.source or '(given)'}: [vary] {v.name}: unit {n} draws "
                                        f"{unit[v.name]:g}, but {why}: clip the distribution with low/high")

    def describe(self) -> str:
        """What it runs, the plans and controllers named (a spec without them gets the defaults)."""
        return (f"{len(self.tasks())} tasks ({self.n_units} units x {len(self.controllers)} controllers "
                f"({', '.join(self.controllers)}) x {len(self.plans)} plans ({', '.join(self.plans)}))")

    def tasks(self) -> list[Task]:
        return [Task(plan, controller, n) for plan in self.plans for controller in self.controllers
                for n in range(self.n_units)]


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)  # TOML's true is no 1


def _integer(data: dict, key: str, default: int, low: int, high: int, where: str) -> int:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise CampaignError(f"{where}: {key} must be an integer, {low} <= {key} <= {high}, not {value!r}")
    return value


def _no_duplicates(key: str, values, where: str) -> None:
    seen: list = []
    for value in values:
        if value in seen:  # 1 == 1.0: one point, twice
            raise CampaignError(f"{where}: {key} names {value!r} twice")
        seen.append(value)


def _defaults() -> dict:
    from plant_sim.model.overrides import tunable  # rig only launches the simulator: imported when needed

    return tunable() | {"seed": 0}


def _out_of_range(name: str, value: float, defaults: dict) -> str:
    """Why a unit cannot take this value of a parameter ("" when it can): the stage's own ranges."""
    from plant_sim.model.overrides import value_problem

    if name == "seed":
        return "" if float(value).is_integer() and 0 <= value <= SEED_MAX else f"a seed is an integer 0..{SEED_MAX}"
    return value_problem(name, float(value))


def _reach(v: Vary) -> list[float]:
    """The extreme values a unit can draw (for normal: its mean and the bounds it is clipped to)."""
    if v.dist == "grid":
        return [float(x) for x in v.grid]
    if v.dist == "uniform":
        return [v.low, v.high]
    if v.dist == "tolerance":
        return [v.nominal * (1 - v.pct / 100), v.nominal * (1 + v.pct / 100)]
    return [v.mean] + [x for x in (v.low, v.high) if math.isfinite(x)]


def _can_differ(v: Vary) -> bool:
    """Whether two units can draw different values of v (a grid's points are not draws)."""
    if v.dist == "grid" or (v.dist == "normal" and v.std == 0):
        return False
    low, high = (v.low, v.high) if v.dist != "tolerance" else sorted(_reach(v))
    if isinstance(_defaults()[v.name], int) and math.isfinite(low) and math.isfinite(high):
        return round(low) != round(high)  # 8.6..9.4 rounds to 9 alone
    return low < high


def _within_range(v: Vary) -> bool:
    """Whether every draw of a normal is kept inside its parameter's range by its clip (its
    low and high are range-checked with the spec; the ranges are bounded on both sides)."""
    return (math.isfinite(v.low) and math.isfinite(v.high)) or v.std == 0


def _vary(name: str, given, where: str) -> Vary:
    defaults = _defaults()
    if name not in defaults:
        raise CampaignError(f"{where}: [vary] {name!r} is not a stage parameter; they are seed, {', '.join(sorted(defaults)[:-1])}")
    if isinstance(given, list):
        given = {"grid": given}
    if not isinstance(given, dict):
        raise CampaignError(f"{where}: [vary] {name} takes a table, e.g. {{ dist = \"normal\", mean = 1, std = 0.1 }} or a list (a grid)")
    given = dict(given)
    if "grid" in given:
        grid = given.pop("grid")
        if not isinstance(grid, list) or not grid or given or not all(_is_number(v) for v in grid):
            raise CampaignError(f"{where}: [vary] {name}: a grid is a non-empty list of numbers and nothing else, "
                                f"not {grid!r}")
        grid = tuple(grid)
        vary = _in_range(Vary(name, "grid", grid=grid), where, defaults)
        if isinstance(defaults[name], int) and not all(isinstance(v, int) for v in grid):
            raise CampaignError(f"{where}: [vary] {name}: an integer parameter's grid holds integers, not {list(grid)!r}")
        _no_duplicates(f"[vary] {name}", grid, where)
        return vary
    if name == "seed":
        raise CampaignError(f"{where}: [vary] seed takes a grid only (it is drawn per unit otherwise)")
    dist = given.pop("dist", None)
    if dist not in DISTRIBUTIONS:
        raise CampaignError(f"{where}: [vary] {name}: dist must be one of {', '.join(DISTRIBUTIONS)} (or give a grid)")
    allowed = {"normal": {"mean", "std", "low", "high"}, "uniform": {"low", "high"}, "tolerance": {"nominal", "pct"}}[dist]
    if set(given) - allowed:
        raise CampaignError(f"{where}: [vary] {name}: {dist} takes {', '.join(sorted(allowed))}, not {', '.join(sorted(set(given) - allowed))}")
    for key, value in given.items():
        if not _is_number(value):
            raise CampaignError(f"{where}: [vary] {name}: {key} must be a number, not {value!r}")
    values: dict[str, Any] = {k: float(v) for k, v in given.items()}  # Vary's float fields, by name
    if dist == "tolerance":
        values.setdefault("nominal", float(defaults[name]))
    vary = Vary(name, dist, **values)
    ok = {"normal": math.isfinite(vary.mean) and math.isfinite(vary.std) and vary.std >= 0 and vary.low < vary.high,
          "uniform": math.isfinite(vary.low) and math.isfinite(vary.high) and vary.low <= vary.high,
          "tolerance": math.isfinite(vary.nominal) and 0 <= vary.pct < 100}[dist]
    if not ok:
        raise CampaignError(f"{where}: [vary] {name}: {dist} needs " + {
            "normal": "a finite mean, std >= 0 (and low < high)", "uniform": "finite low <= high",
            "tolerance": "0 <= pct < 100"}[dist])
    return _in_range(vary, where, defaults)


def _in_range(vary: Vary, where: str, defaults: dict) -> Vary:
    for value in _reach(vary):
        why = _out_of_range(vary.name, value, defaults)
        if why:
            raise CampaignError(f"{where}: [vary] {vary.name}: a unit could take {value:g}, but {why}")
    return vary


@dataclass(frozen=True)
class Task:
    plan: str
    controller: str
    unit: int

    @property
    def file(self) -> str:
        return f"plan={self.plan}/controller={self.controller}/unit-{self.unit:05d}.parquet"


def parse_unit_ref(ref: str) -> tuple[CampaignSpec, int]:
    """'SPEC.toml:N' -> (spec, N)."""
    path, sep, number = ref.rpartition(":")
    if not sep or not (number.isascii() and number.isdigit()):  # (isdigit alone takes '²')
        raise CampaignError(f"--unit takes SPEC.toml:N (a campaign spec and a unit number), not {ref!r}")
    spec = CampaignSpec.load(path)
    spec.unit(int(number))  # in range
    return spec, int(number)


def overrides(unit: dict) -> dict:
    """The stage parameters of a unit (without its seed), for plant_sim.model.overrides."""
    return {k: v for k, v in unit.items() if k != "seed"}


# ---- one task, on a worker -----------------------------------------------------------
class WarmWorker(WorkerPlugin):
    """Each worker loads what a task needs (the numba kernels, the modules run_task imports)
    once, when it joins, not inside its first task."""

    name = "stagerig-warm-worker"

    def setup(self, worker) -> None:
        import plant_sim.bench.direct  # noqa: F401
        import rig.landing_trace  # noqa: F401
        import rig.lockstep  # noqa: F401
        import rig.paper  # noqa: F401
        import rig.reference_sensor  # noqa: F401
        import test_plans.base  # noqa: F401
        from plant_sim.model.stage import load_kernels

        load_kernels()


def run_task(task: Task, unit: dict, options: dict) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run one plan for one controller on one unit, on the direct Stage API. Returns its
    target rows and its summary row. A unit that faults or stalls is a failed unit, with
    the error in its summary row (and what it scored before)."""
    from drivers import StageError, TelemetryHistory
    from plant_sim.bench.direct import DirectStage
    from plant_sim.model.overrides import with_overrides
    from plant_sim.model.params import StageParams
    from plant_sim.model.stage import Stage
    from test_plans.base import PlanContext
    from test_plans.options import send_settings

    from .landing_trace import LandingTrace
    from .lockstep import DirectClock
    from .reference_sensor import TelemetryReference

    started, cpu_started = time.monotonic(), time.process_time()
    plan = find_plan(task.plan)
    direct = DirectStage(Stage(seed=unit["seed"], params=with_overrides(StageParams(), overrides(unit))))
    clock = DirectClock(direct)  # stage time advances as in rig run's lockstep: a replay gives the same rows
    clock.start()
    rows: list[dict] = []
    client = direct.client
    client.before_blocking = clock.run_to_event
    send_settings(client, AXES, task.controller, options)  # as rig.runner does over the bus
    divider = int(options["telemetry_divider"])
    client.set_telemetry_rate(divider)
    telemetry = TelemetryHistory(direct.telemetry.dtype, pull=direct.telemetry.read_batch)  # no thread: pulled as waited for
    telemetry.before_blocking = clock.run_to_trace_row
    traced = LandingTrace(client, int(options.get("landing_trace", 0)), divider)  # it sets the telemetry rate: the grants
    ctx = PlanContext(client=traced, reference=traced.reference(TelemetryReference(telemetry)), controller=task.controller,
                      seed=unit["seed"], options=options, record_target=rows.append, trace=telemetry.between)
    error, extra = "", {}
    try:
        extra = plan.run(ctx)
    except StageError as err:  # TelemetryTimeout and TelemetryGap are StageErrors
        error = f"{type(err).__name__}: {err}"
    targets = pd.DataFrame(rows, columns=list(_TARGET_COLUMNS))
    summary = _summary_row(task, unit, options, plan, targets, extra, error)
    summary |= {"stage_time_s": direct.stage.time_s, "wall_time_s": time.monotonic() - started,
                "cpu_time_s": time.process_time() - cpu_started, "worker": f"{socket.gethostname()}:{os.getpid()}"}
    targets = targets.drop(columns=["plan", "controller"]).assign(unit=task.unit, **unit)
    return targets, pd.DataFrame([summary])


_TARGET_COLUMNS = ("plan", "controller", "axis", "index", "target_mm", "encoder_mm", "reference_mm", "error_um",
                   "settle_time_s", "fine_tune_loops", "pass", "tick")


def _summary_row(task: Task, unit: dict, options: dict, plan, targets: pd.DataFrame, extra: dict, error: str) -> dict:
    errors = targets["error_um"].to_numpy(dtype=float)
    measurements, passed = [], False
    if not error:  # judged as rig run judges (the spec limits; the paper's only where a plan has none)
        from .paper import measurements_of, spec_verdict

        try:
            summary = plan.summarize(targets, extra, options)
            found = measurements_of(plan, task.controller, summary, options)
        except (KeyError, ValueError, ZeroDivisionError) as err:  # too little measured to score
            error = f"{type(err).__name__}: {err}"
        else:
            measurements, passed = [m.as_dict() for m in found], spec_verdict(found) == "pass"
    tolerance = float(options.get("tolerance_um", TOLERANCE_UM))
    return {"unit": task.unit, **unit, "passed": passed, "error": error, "targets": len(targets),
            "pct_within_tol": float(100.0 * np.mean(np.abs(errors) <= tolerance)) if errors.size else math.nan,
            "worst_error_um": float(np.max(np.abs(errors))) if errors.size else math.nan,
            "margin_um": tolerance - float(np.max(np.abs(errors))) if errors.size else math.nan,
            "mean_error_um": float(errors.mean()) if errors.size else math.nan,
            "std_error_um": float(errors.std()) if errors.size else math.nan,
            "fine_tune_loops": int(targets["fine_tune_loops"].sum()), "stage_ticks": int(extra.get("stage_ticks", 0)),
            "measurements": json.dumps(measurements, default=float)}


# ---- the campaign directory ------------------------------------------------------------
def _write_parquet(frame: pd.DataFrame, path: Path, written_for: dict | None = None) -> None:
    """Atomically: a reader (or a resume) sees the whole file or none (pyarrow skips '.' files).
    `written_for` (the task) goes into the file's metadata, for a resume to check."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    table = pa.Table.from_pandas(frame, preserve_index=False)
    if written_for is not None:
        table = table.replace_schema_metadata((table.schema.metadata or {}) | {TASK_KEY: json.dumps(written_for)})
    pq.write_table(table, tmp)
    os.replace(tmp, path)


TASK_KEY = b"stagerig.task"  # a task file's metadata: the campaign's digest, plan, controller and unit


def prepare(spec: CampaignSpec, directory: Path, note: Callable[[str], None] = lambda line: None) -> list[Task]:
    """Create (or check) the campaign directory; returns the tasks still to run. A finished
    task whose files are damaged (cut, deleted, not Parquet, another unit's) is run again: `note` is told
    which, and its files are set aside under hidden names (.NAME.damaged, which readers skip)."""
    directory = Path(directory)
    saved = directory / "campaign.json"
    if (directory / "run.json").exists() or (directory / "results.csv").exists():
        raise CampaignError(f"{directory} is a run folder (rig run's): choose another --out for the campaign")
    from plant_sim.model import PARAMS_VERSION

    from .report import installed_version

    running = {"params_version": PARAMS_VERSION, "version": installed_version()}
    stale = ""
    if saved.exists():
        held = read_json(saved)
        if held.get("digest") != spec.digest:
            raise CampaignError(f"{directory} holds a different campaign (see its campaign.json): choose another --out")
        stale = _other_software(directory, held, running)
    else:
        try:
            directory.mkdir(parents=True, exist_ok=True)
            write_json(saved, spec.as_dict() | {"source": spec.source, "digest": spec.digest} | running)
        except OSError as err:
            raise CampaignError(f"cannot make the campaign directory {directory}: {err.strerror or err}") from None
    todo = []
    ours = {task.file for task in spec.tasks()}
    for part in ("summary", "targets"):
        stray = sorted(str(p) for p in (directory / part).rglob("*.parquet")
                       if not p.name.startswith(".") and p.relative_to(directory / part).as_posix() not in ours)
        if stray:
            note(f"{len(stray)} file(s) under {directory / part} are no task of this campaign and are not counted "
                 f"(the first: {stray[0]})")
    for task in spec.tasks():
        done = (directory / "summary" / task.file).exists()
        why = _damage(directory, task, spec) if done else ""
        if stale and (why or not done):  # a finished campaign can still be reported: nothing is mixed
            raise CampaignError(stale)
        if why:
            for part in ("summary", "targets"):  # the summary first: the task no longer counts as done
                path = directory / part / task.file
                if path.exists():
                    os.replace(path, path.with_name(f".{path.name}.damaged"))
            note(f"{why}: running {task.plan} {task.controller} unit {task.unit} again")
        if why or not done:
            todo.append(task)
    return todo


def _other_software(directory: Path, held: dict, running: dict) -> str:
    """Why tasks of this rig cannot join the campaign in `directory` ("" when they can): it was run
    with another model of the stage (or stagerig: campaigns before it was recorded say none)."""
    for key, what in (("params_version", "simulated-stage parameters"), ("version", "stagerig")):
        if (key in held or key == "params_version") and held.get(key) != running[key]:
            return (f"{directory} holds a campaign run with {what} {held.get(key, 'unrecorded')}, this rig has "
                    f"{running[key]}: continuing it would mix the two; choose a new --out")
    return ""


def _damage(directory: Path, task: Task, spec: CampaignSpec) -> str:
    """Why a finished task's files cannot be trusted ("" when they can): its summary must read as
    one row, its targets file must be Parquet holding the rows that summary counts, both must
    be this task's (written for it, their rows of its unit: its index, seed and parameters), and
    the summary's verdict and figures must be what its targets give."""
    summary, targets = directory / "summary" / task.file, directory / "targets" / task.file
    try:
        summary_table = pq.read_table(summary)
    except (OSError, pa.ArrowException) as err:
        return f"{summary} cannot be read ({err})"
    rows = summary_table.to_pylist()
    if len(rows) != 1 or not isinstance(rows[0].get("targets"), int):
        return f"{summary} is not one task's summary row"
    if not targets.exists():
        return f"{targets} is missing"
    try:
        targets_table = pq.read_table(targets)
    except (OSError, pa.ArrowException) as err:
        return f"{targets} cannot be read ({err})"
    if targets_table.num_rows != rows[0]["targets"]:
        return f"{targets} holds {targets_table.num_rows} rows, its summary {rows[0]['targets']}"
    return _other_task(summary, summary_table, task, spec) or _other_task(targets, targets_table, task, spec) \
        or _rescored(summary, rows[0], targets_table, task, spec)


RESCORED = ("passed", "pct_within_tol", "worst_error_um", "margin_um", "mean_error_um", "std_error_um",
            "fine_tune_loops", "measurements")  # what a task's summary row says of its targets


def _rescored(path: Path, row: dict, targets_table: pa.Table, task: Task, spec: CampaignSpec) -> str:
    """Why a task's summary row is not what its targets give ("" when it is): its verdict and figures
    are scored again from them, as rig report scores a run folder from its results.csv."""
    targets = targets_table.to_pandas().assign(plan=task.plan, controller=task.controller)
    again = _summary_row(task, spec.unit(task.unit), spec.plans[task.plan], find_plan(task.plan), targets,
                         {"stage_ticks": row.get("stage_ticks", 0)}, row.get("error") or "")
    for key in RESCORED:
        said, given = row.get(key), again[key]
        if said != given and not (isinstance(said, float) and isinstance(given, float) and math.isnan(said) and math.isnan(given)):
            return f"{path} says {key} {said!r}, its targets give {given!r}"
    return ""


def _other_task(path: Path, table: pa.Table, task: Task, spec: CampaignSpec) -> str:
    """Why a task file holds another task's rows ("" when they are this task's): its rows are not
    of this task's unit, or another campaign, plan, controller or unit wrote it, or it does not say
    which (the rows alone do not tell one controller's from another's)."""
    want = {"unit": task.unit} | spec.unit(task.unit)
    for name in [*want, *sorted(set(_defaults()) & set(table.column_names) - set(want))]:
        if name not in table.column_names:
            return f"{path} has no column {name}: it is no file of unit {task.unit}"
        if name not in want:
            return f"{path} varies {name}, which unit {task.unit} of this campaign does not"
        other = [value for value in table.column(name).to_pylist() if value != want[name]]
        if other:
            return f"{path} holds another unit's rows: its {name} is {other[0]!r}, unit {task.unit}'s {want[name]!r}"
    written = (table.schema.metadata or {}).get(TASK_KEY)
    if written is None:  # saved again by another program (pandas drops it), or by a rig before it was recorded
        return f"{path} does not say which task it was written for (its {TASK_KEY.decode()} metadata is gone)"
    if written is not None and written != json.dumps(_written_for(task, spec)).encode():
        return f"{path} is another task's file (written for {written.decode(errors='replace')})"
    return ""


def _written_for(task: Task, spec: CampaignSpec) -> dict:
    return {"campaign": spec.digest, "plan": task.plan, "controller": task.controller, "unit": task.unit}


def save_result(directory: Path, spec: CampaignSpec, task: Task, targets: pd.DataFrame, summary: pd.DataFrame) -> None:
    """Targets first, the summary last: a task counts as done once its summary is there."""
    _write_parquet(targets, Path(directory) / "targets" / task.file, _written_for(task, spec))
    _write_parquet(summary, Path(directory) / "summary" / task.file, _written_for(task, spec))


def read_summary(directory: Path, spec: CampaignSpec | None = None) -> pd.DataFrame:
    """Every task's summary row; with `spec`, of that campaign's tasks only (the files prepare()
    checked): a file of no task of it (another spec's partition, a copy) is not counted."""
    path = Path(directory) / "summary"
    if not path.exists():
        return pd.DataFrame()
    try:
        if spec is None:
            out = pd.read_parquet(path)
        else:
            held = [task for task in spec.tasks() if (path / task.file).exists()]
            if not held:
                return pd.DataFrame()
            out = pd.concat([pd.read_parquet(path / task.file).assign(plan=task.plan, controller=task.controller)
                             for task in held], ignore_index=True)
    except (OSError, pa.ArrowException) as err:
        raise CampaignError(f"{path} cannot be read as a Parquet dataset: {err}") from None
    for column in ("plan", "controller"):
        out[column] = out[column].astype(str)
    return out.sort_values(["plan", "controller", "unit"]).reset_index(drop=True)


def read_targets(directory: Path) -> pd.DataFrame:
    out = pd.read_parquet(Path(directory) / "targets")
    for column in ("plan", "controller"):
        out[column] = out[column].astype(str)
    return out.sort_values(["plan", "controller", "unit", "axis", "index"]).reset_index(drop=True)


# ---- on Dask -------------------------------------------------------------------------------
def _has_dashboard() -> bool:
    try:
        import bokeh  # noqa: F401  (the dashboard needs it)
    except ImportError:
        return False
    return True


# An embedded cluster's own bookkeeping, off the cores its tasks need: idle, its scheduler and
# 2 workers took 7 % of a core with Dask's defaults, 1.3 % with these (benchmarks/campaign.py).
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,  # the statistical profiler: a stack sample every 10 ms
    "distributed.admin.tick.interval": "1s",  # event-loop health checks (20 ms)
    "distributed.admin.system-monitor.interval": "5s",  # CPU/memory/network samples (500 ms)
    "distributed.worker.memory.monitor-interval": "1s",  # (100 ms)
}


def check_scheduler(address: str) -> str:
    """A Dask scheduler's address, PROTOCOL://HOST:PORT (tcp, tls, ws, wss, ucx; tcp when none is given)."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, location = parse_address(address)
        host, port = parse_host_port(location)
    except (ValueError, TypeError):
        host, port, scheme = "", 0, ""
    if scheme not in set(backends) - {"inproc"} or not host or not 1 <= int(port) <= 65535:
        raise CampaignError(f"--scheduler takes a Dask scheduler's address, tcp://HOST:PORT (e.g. tcp://head:8786), "
                            f"not {address!r}")
    return address


MAX_WORKERS_PER_CORE = 4  # an embedded cluster's processes, each a whole unit's simulation


def check_workers(workers: int | None) -> None:
    """--workers of the embedded cluster: 1 .. 4 per core (more only queue for the cores; a bigger
    cluster is a real one: --scheduler)."""
    cores = len(os.sched_getaffinity(0))
    if workers is not None and not 1 <= workers <= MAX_WORKERS_PER_CORE * cores:
        raise CampaignError(f"--workers {workers}: 1 to {MAX_WORKERS_PER_CORE * cores} on this machine of {cores} cores "
                            f"(for more, start a Dask cluster and give --scheduler)")


def _connect(scheduler: str, deadline_s: float = 20.0) -> Client:
    """Client(scheduler), but within `deadline_s` whatever answers there: a server that is not a Dask
    scheduler can keep the handshake waiting forever, or send what Dask reads as a huge frame."""
    done: dict = {}

    def connect():
        try:
            done["client"] = Client(scheduler, timeout="10s")
        except BaseException as err:  # MemoryError too: what answered is no Dask scheduler
            done["error"] = err

    thread = threading.Thread(target=connect, name="dask connect", daemon=True)
    thread.start()
    thread.join(deadline_s)
    if "client" in done:
        return done["client"]
    why = "no answer a Dask scheduler gives" if thread.is_alive() else f"{type(done['error']).__name__}: {done['error']}"
    raise CampaignError(f"no Dask scheduler at {scheduler}: {why}".splitlines()[0])


def open_client(scheduler: str | None = None, workers: int | None = None) -> Client:
    """A client of the scheduler at `scheduler`, or of an embedded LocalCluster: one
    process per core, one thread each (the numba kernels hold the GIL)."""
    if scheduler:
        check_scheduler(scheduler)
        return _connect(scheduler)
    check_workers(workers)
    n = workers or len(os.sched_getaffinity(0))
    with dask.config.set(QUIET_CLUSTER):  # the workers the cluster starts take it with them
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0" if _has_dashboard() else None,
                               silence_logs=logging.CRITICAL)  # a worker cut off by Ctrl-C is no news
    return Client(cluster)  # client.cluster: closed with the client


def close_client(client: Client) -> None:
    cluster = client.cluster  # the LocalCluster open_client made, None for a scheduler's address
    client.close()
    if cluster is not None:
        cluster.close()


def dashboard(client: Client) -> str:
    link = client.dashboard_link if _has_dashboard() else None
    return f"dashboard {link}" if link else "no dashboard (install bokeh for one)"


def execute(spec: CampaignSpec, directory: Path, client: Client,
            progress: Callable[[int, int], None] = lambda done, total: None) -> pd.DataFrame:
    """Run every task not yet in `directory` on the client's cluster, writing each as it
    finishes; returns the summary of the whole campaign. On Ctrl-C the tasks still queued
    are cancelled; what finished stays."""
    todo = prepare(spec, directory)
    total = len(spec.tasks())
    done = total - len(todo)
    progress(done, total)
    if todo:
        client.register_plugin(WarmWorker())
        futures = {client.submit(run_task, task, spec.unit(task.unit), spec.plans[task.plan],
                                 key=f"stagerig-{spec.digest}-{task.plan}-{task.controller}-{task.unit}",
                                 retries=spec.retries, pure=False): task for task in todo}
        failed = []
        try:
            for future in as_completed(futures):
                if future.status != "finished":  # raised after its retries, or its workers kept dying
                    failed.append(f"{futures[future]}: {type(future.exception()).__name__}: {future.exception()}")
                    continue
                targets, summary = future.result()
                save_result(directory, spec, futures[future], targets, summary)
                done += 1
                progress(done, total)
        finally:
            client.cancel(list(futures))
        if failed:
            raise TaskFailed(f"{len(failed)} task(s) failed, the first: {failed[0]}")
    return read_summary(directory, spec)


# ---- what the campaign says ------------------------------------------------------------
def wilson(passed: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a proportion (95 % by default)."""
    if n == 0:
        return math.nan, math.nan
    p = passed / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half))  # the yield inside, rounding or not


def distinct_stages(summary: pd.DataFrame) -> pd.Series:
    """True for each summary row that is no copy of an earlier row's stage (the same plan,
    controller, rod seed and parameters, integer ones rounded as the stage takes them):
    a copy gives the same rows, so it is no independent unit."""
    defaults = _defaults()
    key = pd.DataFrame({c: summary[c].round() if isinstance(defaults[c], int) and c != "seed" else summary[c]
                        for c in summary.columns if c in defaults})
    return ~pd.concat([summary[["plan", "controller"]], key], axis=1).duplicated()


def yields(summary: pd.DataFrame) -> pd.DataFrame:
    """Per plan and controller: distinct units, passed, yield and its Wilson 95 % interval, and
    the copies (units that were the same stage as another: counted once)."""
    rows = []
    distinct = distinct_stages(summary) if len(summary) else pd.Series(dtype=bool)
    for (plan, controller), group in summary.groupby(["plan", "controller"], sort=True):
        counted = group[distinct[group.index]]
        n, k = len(counted), int(counted["passed"].sum())
        low, high = wilson(k, n)
        rows.append({"plan": plan, "controller": controller, "units": n, "passed": k, "yield": k / n,
                     "yield_low": low, "yield_high": high, "copies": len(group) - n})
    return pd.DataFrame(rows, columns=["plan", "controller", "units", "passed", "yield", "yield_low", "yield_high",
                                       "copies"])


def verdict(spec: CampaignSpec, summary: pd.DataFrame) -> bool:
    """Every (plan, controller) has all its units and at least required_yield of them pass."""
    table = yields(summary)
    return len(summary) == len(spec.tasks()) and bool((table["yield"] >= spec.required_yield).all())


def replay_command(spec: CampaignSpec, plan: str, controller: str, unit: int) -> str:
    """The command that replays a task over the bus (the plan's options come from the spec)."""
    return f"rig run {plan} --controller {controller} --unit {spec.source or 'SPEC.toml'}:{unit}"


# ---- the command ---------------------------------------------------------------------------
def unit_replay(ref: str, plan: str) -> tuple[int, dict, list[str]]:
    """For `rig run PLAN --unit SPEC.toml:N`: the unit's seed, the campaign's options of
    PLAN, and the plant-sim arguments that give the simulated stage the unit's parameters
    (the JSON itself: run.json then records them with the run, for resume)."""
    spec, n = parse_unit_ref(ref)
    if plan not in spec.plans:
        raise CampaignError(f"the campaign {spec.source} has no plan {plan!r} (it has {', '.join(spec.plans)})")
    unit = spec.unit(n)
    return unit["seed"], dict(spec.plans[plan]), ["--params-json", json.dumps(overrides(unit))]


def main(spec_path: Path, out: Path | None, scheduler: str | None, workers: int | None, console) -> int:
    """`rig campaign`: run (or continue) the campaign, write its report; the exit code."""
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    try:
        spec = CampaignSpec.load(spec_path)
        if scheduler is not None:
            check_scheduler(scheduler)
        check_workers(workers)
        spec.check_units()
        directory = Path(out) if out else Path("campaigns") / Path(spec_path).stem
        todo = prepare(spec, directory, lambda line: console.print(f"[yellow]{escape(line)}[/]", highlight=False))
        client = open_client(scheduler, workers) if todo else None
        if client is None:
            console.print(f"every task of this campaign is in {directory} already")
            return _conclude(spec, directory, read_summary(directory, spec), console)
    except BadInput as err:
        console.print(f"[red]{escape(str(err))}[/]", highlight=False)
        return 2
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    try:
        workers_now = len(client.scheduler_info().get("workers", {}))
        console.print(f"{spec.describe()} on {workers_now} workers; {dashboard(client)}")
        with Progress(*columns, console=console) as bar:
            task = bar.add_task(directory.name, total=len(spec.tasks()))
            summary = execute(spec, directory, client, lambda done, total: bar.update(task, completed=done))
    except KeyboardInterrupt:
        console.print(f"[yellow]interrupted: finished tasks are in {directory}.[/] Continue with the same command.")
        return 130
    except BadInput as err:  # a summary file that cannot be read
        console.print(f"[red]{escape(str(err))}[/]", highlight=False)
        return 2
    except Exception as err:  # a task that failed after its retries, a scheduler that went away
        console.print(f"[red]the campaign stopped: {type(err).__name__}: {err}.[/] Finished tasks are in {directory}; "
                      f"continue with the same command.")
        return 3
    finally:
        close_client(client)
    return _conclude(spec, directory, summary, console)


def _conclude(spec: CampaignSpec, directory: Path, summary: pd.DataFrame, console) -> int:
    from .campaign_report import write_report

    report = write_report(directory, spec, summary)
    for row in yields(summary).to_dict("records"):
        console.print(f"{row['plan']} {row['controller']}: {row['passed']}/{row['units']} units pass, yield {row['yield']:.1%} "
                      f"(95 % CI {row['yield_low']:.1%}..{row['yield_high']:.1%})"
                      + (f"; {row['copies']} more were copies of these units, counted once" if row["copies"] else ""))
    ok = verdict(spec, summary)
    console.print(f"[{'green' if ok else 'red'}]campaign: {'pass' if ok else 'fail'}[/] (required yield "
                  f"{spec.required_yield:.0%}) -> {report}")
    return 0 if ok else 1


__all__ = ["MAX_UNITS", "CampaignError", "CampaignSpec", "Task", "TaskFailed", "Vary", "check_scheduler", "close_client",
           "dashboard", "execute",
           "main", "open_client", "parse_unit_ref", "read_summary", "read_targets", "replay_command", "run_task",
           "unit_replay", "verdict", "wilson", "yields"]
