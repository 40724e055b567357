"""The suite's own fixtures; the helpers are in rig.testing (tests import them from there).

Every test that starts a simulator process or runs the rig end to end is marked `e2e`:
`pytest -m "not e2e"` gives the quick feedback."""

from __future__ import annotations

import pytest

pytest.register_assert_rewrite("rig.testing")  # its asserts (same_results, ...) explain themselves too

from rig.testing import plant_sim_process  # noqa: E402  (after the rewrite hook)

pytest_plugins = ["pytester"]  # for testing the stagerig pytest plugin


@pytest.fixture(scope="module")
def slcan_sim():
    with plant_sim_process("--transport", "slcan", "--slcan-ports", "2", "--speed", "max", "--seed", "0") as endpoints:
        yield endpoints
