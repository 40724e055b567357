"""JUnit XML of the rig's verdicts, for CI dashboards: `rig run --junit FILE` gives one test case
per measurement (classname plan.controller, name the measurement and its kind, a failure
with value and limit); `rig compare --junit FILE` one per comparison (a failure when regressed)."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

from .errors import BadInput
from .results import run_file_of

RIG_SUITES = ("rig run ", "rig compare")  # the names our <testsuites> begin with


def check_target(path: Path, run_folders: Iterable[Path | None] = (), also: Iterable[Path] = ()) -> None:
    """Before anything runs: refuse (BadInput) a --junit FILE that would write over what the rig
    keeps: a file of a run folder involved (`run_folders`, or one FILE is in), one the command
    writes itself (`also`), or an existing file that is not a JUnit report the rig wrote."""
    path = Path(path)
    folder = run_file_of(path, [f for f in run_folders if f is not None])
    if folder is not None:
        raise BadInput(f"--junit {path} is a file the rig keeps in the run folder {folder}: give another name, "
                       f"e.g. --junit {folder / 'junit.xml'}")
    if any(os.path.realpath(path) == os.path.realpath(other) for other in also):
        raise BadInput(f"--junit {path} is a file this command writes itself: give another name")
    if path.is_file() and path.stat().st_size and not _rig_junit(path):
        raise BadInput(f"--junit {path} exists and is not a JUnit report of the rig: it would be overwritten; "
                       "remove it or give another name")


def _rig_junit(path: Path) -> bool:
    """Whether `path` begins like a JUnit file write_junit wrote (only its first element is read)."""
    try:
        with open(path, "rb") as f:
            for _, element in ET.iterparse(f, events=("start",)):
                return element.tag == "testsuites" and (element.get("name") or "").startswith(RIG_SUITES)
    except (OSError, ET.ParseError):
        pass
    return False


def run_junit(summary: dict, expected_controllers: list[str] | None = None) -> ET.ElementTree:
    """A testsuite per kind of limit (spec, paper): every measurement of every controller.
    A controller that was to run and has no results is a failed test case of its own."""
    plan = summary["plan"]
    suites = ET.Element("testsuites", name=f"rig run {plan}")
    by_kind: dict[str, ET.Element] = {}

    def suite(kind: str) -> ET.Element:
        if kind not in by_kind:
            by_kind[kind] = ET.SubElement(suites, "testsuite", name=f"{plan} {kind}")
        return by_kind[kind]

    for controller, measurements in summary.get("measurements", {}).items():
        for m in measurements:
            kind = m.get("kind", "spec")
            case = ET.SubElement(suite(kind), "testcase", classname=f"{plan}.{controller}", name=f"{m['name']} [{kind}]")
            value = f"{m['value']:.6g}" if isinstance(m["value"], float) else str(m["value"])
            text = f"{value} {m['unit']}".strip()
            if m.get("limit") and not m["passed"]:
                ET.SubElement(case, "failure", message=f"{text} outside limit {m['limit']}", type=kind).text = \
                    f"{m['name']}: {text}, limit {m['limit']} ({kind})"
            else:
                ET.SubElement(case, "system-out").text = f"{text}" + (f", limit {m['limit']}" if m.get("limit") else "")
    for controller in expected_controllers or []:
        if controller not in summary.get("measurements", {}):
            case = ET.SubElement(suite("spec"), "testcase", classname=f"{plan}.{controller}", name="run complete [spec]")
            ET.SubElement(case, "failure", message=f"{controller} has no results: the run is incomplete", type="spec")
    _count(suites)
    return ET.ElementTree(suites)


def stopped_junit(plan: str, controllers: list[str], exit_code: int, directory: Path) -> ET.ElementTree:
    """A run that ended before its verdict (the stage died, Ctrl-C): one error per controller."""
    suites = ET.Element("testsuites", name=f"rig run {plan}")
    suite = ET.SubElement(suites, "testsuite", name=f"{plan} spec")
    for controller in controllers:
        case = ET.SubElement(suite, "testcase", classname=f"{plan}.{controller}", name="run complete [spec]")
        ET.SubElement(case, "error", message=f"the run stopped before its verdict (exit code {exit_code}); "
                                             f"finish it with: rig resume {directory}", type="stopped")
    _count(suites)
    suite.set("errors", str(len(controllers)))
    suites.set("errors", str(len(controllers)))
    return ET.ElementTree(suites)


def compare_junit(comparisons: list[dict]) -> ET.ElementTree:
    suites = ET.Element("testsuites", name="rig compare")
    by_plan: dict[str, ET.Element] = {}
    for c in comparisons:
        suite = by_plan.setdefault(c["plan"], ET.SubElement(suites, "testsuite", name=f"{c['plan']} compare"))
        case = ET.SubElement(suite, "testcase", classname=f"{c['plan']}.{c['controller']}",
                             name=f"{c['axis']} {c['run_a']} -> {c['run_b']}")
        changes = "; ".join(f"{name} {m['a']:.3f} -> {m['b']:.3f} ({m['verdict']})" for name, m in c["metrics"].items())
        if c["verdict"] == "regressed":
            ET.SubElement(case, "failure", message=f"regressed: {changes}", type="regression").text = changes
        else:
            ET.SubElement(case, "system-out").text = f"{c['verdict']}: {changes}"
    _count(suites)
    return ET.ElementTree(suites)


def _count(suites: ET.Element) -> None:
    total = failed = 0
    for suite in suites.findall("testsuite"):
        cases = suite.findall("testcase")
        failures = sum(case.find("failure") is not None for case in cases)
        suite.set("tests", str(len(cases)))
        suite.set("failures", str(failures))
        suite.set("errors", "0")
        total, failed = total + len(cases), failed + failures
    suites.set("tests", str(total))
    suites.set("failures", str(failed))


def write_junit(tree: ET.ElementTree, path: Path) -> Path:
    path = Path(path)
    ET.indent(tree)
    tree.write(path, encoding="utf-8", xml_declaration=True)
    return path
