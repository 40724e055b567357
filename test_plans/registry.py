"""The installed plans: each entry point of the `stagerig.plans` group names a Plan class
(the built-in ones in stagerig's pyproject.toml, a user's in their own package's), so
`rig run NAME` finds a plan without the rig knowing it."""

from __future__ import annotations

from functools import cache
from importlib.metadata import EntryPoint, entry_points
from typing import TypeVar
from collections.abc import Callable

from .base import PAPER, SPEC, STAGES, Limit, Measurement, Plan
from .options import COMMON, GAINS, Option, OptionError

GROUP = "stagerig.plans"
REQUIRED = ("total_steps", "run", "summarize", "measurements")
T = TypeVar("T")


class PlanError(OptionError):
    """A plan that is not installed, or whose entry point does not give a usable Plan."""


def _entry_points() -> dict[str, EntryPoint]:
    found: dict[str, EntryPoint] = {}
    for point in entry_points(group=GROUP):
        found.setdefault(point.name, point)  # the first on sys.path wins, as for imports
    return found


def plan_names() -> list[str]:
    """The installed plans' names, without importing them."""
    return list(_entry_points())


@cache
def find_plan(name: str) -> Plan:
    """The plan registered as `name`, loaded and checked; PlanError (one line) if it cannot be used."""
    points = _entry_points()
    if not points:
        raise PlanError(f"no plans are installed (no {GROUP!r} entry points): reinstall stagerig (pip install -e .)")
    if name not in points:
        raise PlanError(f"no plan {name!r}; plans: {', '.join(points)}")
    where = f"plan {name} ({points[name].value})"
    try:
        loaded = points[name].load()
        plan = loaded() if isinstance(loaded, type) else loaded
    except Exception as err:  # a third-party plan may fail in any way: one line, not a traceback
        why = str(err).splitlines()[0] if str(err) else ""
        raise PlanError(f"{where} cannot be loaded: {type(err).__name__}{': ' + why if why else ''}") from None
    if not isinstance(plan, Plan):
        raise PlanError(f"{where} is not a test_plans.Plan")
    missing = [step for step in REQUIRED if getattr(type(plan), step) is getattr(Plan, step)]
    if missing:
        raise PlanError(f"{where} does not define {', '.join(missing)}")
    if plan.name != name:
        raise PlanError(f"{where} calls itself {plan.name!r}: the entry point's name and the plan's must be the same")
    if not isinstance(plan.options, dict) or not all(isinstance(o, Option) for o in plan.options.values()):
        raise PlanError(f"{where}: its options are not a dict of test_plans.Option")
    for key, option in plan.options.items():
        if problem := _option_problem(key, option):
            raise PlanError(f"{where}: its option {key} {problem}")
    stages = plan.stages
    if not isinstance(stages, tuple) or not stages or not set(stages) <= set(STAGES):
        raise PlanError(f"{where}: its stages {stages!r} are not a tuple of {', '.join(STAGES)}")
    return plan


def _option_problem(key: str, option: Option) -> str | None:
    """Why a plan's own option cannot be used (a common option's name, no range, a default outside it), or None."""
    if key in COMMON or key in GAINS:
        return "has the name of an option every plan takes (rig plans lists them): give it a name of its own"
    if option.kind not in (int, float, str):
        return f"is of type {getattr(option.kind, '__name__', option.kind)!r}: an option is an int, float or str"
    if option.kind is not str and not all(isinstance(end, (int, float)) and not isinstance(end, bool)
                                           for end in (option.low, option.high)):
        return "has no range (low and high)"
    try:
        if option.default is not None:  # None: not set unless the run gives it
            option.parse(key, option.default)
    except OptionError as err:
        return f"has a default it refuses itself ({err})"
    return None


def call_hook(plan: Plan, hook: str, work: Callable[[], T]) -> T:
    """work(), which calls plan.<hook> and uses what it gives: a plan's own bug there is
    PlanError (one line), not a traceback after its run."""
    try:
        return work()
    except Exception as err:
        why = str(err).splitlines()[0] if str(err) else ""
        raise PlanError(f"plan {plan.name}: its {hook} failed ({type(err).__name__}{': ' + why if why else ''})") from None


def checked_measurements(plan: Plan, found) -> list[Measurement]:
    """What plan.measurements (and paper_measurements) gave, if it is a list of Measurements
    with numbers for values; else PlanError (one line): a verdict is never made from anything else."""
    if not isinstance(found, list):
        raise PlanError(f"plan {plan.name}: its measurements are a {type(found).__name__}, not a list of Measurement")
    for item in found:
        if not isinstance(item, Measurement):
            raise PlanError(f"plan {plan.name}: its measurements hold {item!r}, which is not a Measurement")
        value = item.value  # None: nothing was measured (its limit does not hold)
        if value is not None and (isinstance(value, (bool, str)) or not hasattr(value, "__float__")):
            raise PlanError(f"plan {plan.name}: its measurement {item.name!r} is {value!r}, not a number")
        if item.limit is not None and not isinstance(item.limit, Limit) or item.kind not in (SPEC, PAPER):
            raise PlanError(f"plan {plan.name}: its measurement {item.name!r} has a limit or kind that is not "
                            f"a test_plans.Limit and {SPEC!r} or {PAPER!r}")
    return found


def installed_plans() -> dict[str, Plan | PlanError]:
    """Every installed plan, or why it cannot be used."""
    out: dict[str, Plan | PlanError] = {}
    for name in plan_names():
        try:
            out[name] = find_plan(name)
        except PlanError as err:
            out[name] = err
    return out
