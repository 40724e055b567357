"""Plans found through the `stagerig.plans` entry points: the example plan of
docs/writing-a-plan.md installed from its own package runs end to end; a broken plan is one
line and exit 2; the rig's generic parts name no plan."""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from test_plans import installed_plans
from test_plans.options import GAIN_GROUPS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "repeatability_plan"


def install(site: Path, distribution: str, entry_points: dict[str, str], package: Path | None = None) -> None:
    """What `pip install` leaves that importlib.metadata reads: the package and a dist-info
    with its METADATA and entry_points.txt (a folder on PYTHONPATH is a site like any other)."""
    site.mkdir(parents=True, exist_ok=True)
    if package is not None:
        shutil.copytree(package, site / package.name)
    info = site / f"{distribution.replace('-', '_')}-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[stagerig.plans]\n" + "".join(f"{k} = {v}\n" for k, v in entry_points.items()))


def rig_with(site: Path | str, *args: str) -> subprocess.CompletedProcess:
    path = os.pathsep.join(filter(None, [str(site), str(ROOT), os.environ.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], env=dict(os.environ, PYTHONPATH=path), cwd=ROOT,
                          text=True, capture_output=True, timeout=600)


def install_project(tmp_path_factory, project_dir: Path, package: str) -> Path:
    """A site folder holding the plan package of project_dir, installed as its pyproject.toml says."""
    project = tomllib.loads((project_dir / "pyproject.toml").read_text())
    site = tmp_path_factory.mktemp("site")
    install(site, project["project"]["name"], project["project"]["entry-points"]["stagerig.plans"], project_dir / package)
    return site


@pytest.fixture(scope="module")
def example_site(tmp_path_factory) -> Path:
    """The example plan installed as its pyproject.toml says."""
    return install_project(tmp_path_factory, EXAMPLE, "repeatability_plan")


@pytest.mark.e2e  # runs the rig as a process
def test_a_plan_of_ones_own_runs_with_its_rows_report_section_and_verdict(example_site, tmp_path):
    out = tmp_path / "run"
    done = rig_with(example_site, "run", "repeatability", "-o", "count=6", "-o", "target_mm=5", "-o", "max_spread_um=2.5",
                    "--controller", "smc,smc-ft", "--rerun", "off", "--out", str(out))
    assert "Traceback" not in done.stderr
    # SMC alone lands 1 of 6 outside +-2 um (a spread of 3.3 um from the two sides); fine tuning all within (1.6 um)
    assert done.returncode == 1, done.stderr
    rows = pd.read_csv(out / "results.csv")
    assert set(rows["plan"]) == {"repeatability"} and len(rows) == 12
    assert sorted(rows[rows["controller"] == "smc-ft"]["index"]) == list(range(6))
    assert (rows["target_mm"] == 5.0).all()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["verdicts"] == {"smc": "fail", "smc-ft": "pass"} and summary["outcome"] == "fail"
    assert summary["paper_verdict"] == "not compared"
    spread = {c: s["spread_um"] for c, s in summary["controllers"].items()}
    assert spread["smc"] > 2.5 >= spread["smc-ft"]
    report = (out / "report.md").read_text()
    assert "## Repeatability" in report and "| controller | landings | mean (um) |" in report
    assert "| SMC + fine tuning | 6 |" in report and "](figures/repeatability.png)" in report
    assert (out / "figures" / "repeatability.png").exists()
    assert "repeatability: spec fail (smc fail, smc-ft pass)" in done.stderr
    again = rig_with(example_site, "report", str(out))  # rebuilt from the folder, as for a built-in plan
    assert again.returncode == 1 and "## Repeatability" in again.stdout


@pytest.mark.e2e  # runs the rig as a process
def test_rig_plans_lists_a_plan_of_ones_own_with_its_options(example_site):
    done = rig_with(example_site, "plans")
    assert done.returncode == 0, done.stderr
    assert "repeatability: Repeatability: one X target N times from alternating sides" in done.stdout
    assert "-o approach_mm=...  each landing starts this far below or above the target (default 2.0; a number in 0.01..9)" \
        in done.stdout
    assert "fig11:" in done.stdout and "-o max_multiple=...  run k = 1..K only" in done.stdout


@pytest.mark.e2e  # runs the rig as a process
def test_rig_run_help_names_the_installed_plans(example_site):
    done = rig_with(example_site, "run", "--help")
    assert done.returncode == 0 and "repeatability" in done.stdout and "tile-scan" in done.stdout


@pytest.mark.e2e  # runs the rig as a process
@pytest.mark.parametrize("entry, why", [
    ("no_such_module:Plan", "plan broken (no_such_module:Plan) cannot be loaded: ModuleNotFoundError: No module named"),
    ("test_plans.options:Option", "plan broken (test_plans.options:Option) cannot be loaded: TypeError"),
    ("test_plans.base:Plan", "plan broken (test_plans.base:Plan) does not define total_steps, run, summarize, measurements"),
    ("test_plans.step_sweep:StepSweep", "plan broken (test_plans.step_sweep:StepSweep) calls itself 'fig11'"),
])
def test_a_broken_plan_is_one_line_and_exit_2(tmp_path, entry, why):
    site = tmp_path / "site"
    install(site, "broken-plan", {"broken": entry})
    done = rig_with(site, "run", "broken", "--rerun", "off", "--out", str(tmp_path / "run"))
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1 and why in lines[0], done.stderr
    assert not (tmp_path / "run").exists()
    listed = rig_with(site, "plans")  # the others are still listed; the broken one is named
    assert listed.returncode == 2 and "fig11:" in listed.stdout and why in listed.stderr


def test_the_walk_through_quotes_the_example_word_for_word():
    text = (ROOT / "docs" / "writing-a-plan.md").read_text()
    blocks = re.findall(r"```(python|toml)\n(.*?)```", text, re.S)
    sources = {"python": (EXAMPLE / "repeatability_plan" / "__init__.py").read_text(),
               "toml": (EXAMPLE / "pyproject.toml").read_text()}
    assert len(blocks) >= 5
    for kind, block in blocks:
        assert block in sources[kind], block


RIG_GENERIC = ("runner.py", "report.py", "figures.py", "html_report.py", "paper.py")


@pytest.mark.parametrize("name", RIG_GENERIC)
def test_the_rigs_generic_parts_name_no_plan(name):
    plans = set(installed_plans()) - set(GAIN_GROUPS)  # "profile" is also the motion profile's settings
    tree = ast.parse((ROOT / "rig" / name).read_text())
    named = {node.value for node in ast.walk(tree) if isinstance(node, ast.Constant) and node.value in plans}
    assert not named, f"rig/{name} names the plans {named}"


BAD_REPORT = '''from repeatability_plan import Repeatability


class BadReport(Repeatability):
    """Repeatability whose report section has a bug."""

    name = "bad-report"

    def report_sections(self, summary):
        return [summary["no such key"]]
'''


@pytest.mark.e2e  # runs the rig as a process
def test_a_plan_whose_report_fails_keeps_its_rows_and_says_so_in_one_line(example_site, tmp_path):
    site = tmp_path / "site"
    install(site, "bad-report", {"bad-report": "bad_report:BadReport"})
    (site / "bad_report.py").write_text(BAD_REPORT)
    out = tmp_path / "run"
    done = rig_with(os.pathsep.join([str(site), str(example_site)]), "run", "bad-report", "-o", "count=2",
                    "--controller", "smc-ft", "--rerun", "off", "--out", str(out))
    lines = [line for line in done.stderr.splitlines() if line.strip() and "━" not in line]
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert lines == ["rig: plan bad-report: its report_sections failed (KeyError: 'no such key')"]
    assert len(pd.read_csv(out / "results.csv")) == 2  # what it measured is kept


def test_loading_every_plan_stays_light():
    """Plans draw with matplotlib only when asked for figures, and never reach into the rig or the simulator."""
    code = ("import sys; from test_plans import find_plan, plan_names; [find_plan(n) for n in plan_names()]; "
            "print(sorted(m for m in ('matplotlib', 'rig', 'plant_sim', 'numba') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, text=True, capture_output=True, timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "[]", done.stderr
