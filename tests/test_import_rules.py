"""The one-way data flow, as imports: drivers and test_plans never import the simulator
(they work the same against a real stage); rig imports it only where it launches it or
speaks its clock protocol."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from rig.testing import ENV, ROOT

# rig modules that may import plant_sim, and why
LAUNCHERS = {
    "rig/campaign.py": "runs simulated stages in-process on the dask workers",
    "rig/lockstep.py": "speaks the simulator's clock protocol (plant_sim/simulator.dbc)",
    "rig/simulator.py": "starts plant-sim, and asks it first whether it takes the run's arguments",
    "rig/testing/virtual.py": "starts an in-process simulated stage for tests",
}
# imports still to go (issue 10): this list only shrinks
KNOWN_LEAKS = {
    "rig/report.py": "StageParams for the report's parameter table",
}


def imported_modules(path: Path) -> set[str]:
    """The absolute modules a source file imports (import x, from x import y, importlib.import_module("x"))."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            found.add(node.args[0].value)
    return found


def importers_of_plant_sim(package: str) -> set[str]:
    return {str(path.relative_to(ROOT)) for path in sorted((ROOT / package).rglob("*.py"))
            if any(m == "plant_sim" or m.startswith("plant_sim.") for m in imported_modules(path))}


def test_drivers_and_test_plans_never_import_the_simulator():
    assert importers_of_plant_sim("drivers") == set()
    assert importers_of_plant_sim("test_plans") == set()


def test_importing_every_module_of_drivers_and_test_plans_loads_no_simulator():
    code = ("import importlib, pkgutil, sys, drivers, test_plans\n"
            "for package in (drivers, test_plans):\n"
            "    for module in pkgutil.walk_packages(package.__path__, package.__name__ + '.'):\n"
            "        importlib.import_module(module.name)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('plant_sim', 'numba')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, cwd=ROOT, check=True)
    assert done.stdout.strip() == "[]"


def test_rig_imports_the_simulator_only_where_it_launches_it():
    assert importers_of_plant_sim("rig") == set(LAUNCHERS) | set(KNOWN_LEAKS)
