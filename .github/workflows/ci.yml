# For a copy of this repository hosted on GitHub. GitHub's Ubuntu runners have a kernel
# with CAN, so vcan0 is brought up directly (as python-can's own CI does) instead of
# through ci/vcan-vm.
name: ci

on:
  push:
  pull_request:

jobs:
  test:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"

      - name: Bring up vcan0
        run: |
          sudo apt-get update
          sudo apt-get install -y linux-modules-extra-$(uname -r)
          sudo modprobe vcan
          sudo ip link add dev vcan0 type vcan
          sudo ip link set up vcan0
          ip -details link show vcan0

      - name: Install
        run: python -m venv .venv && .venv/bin/pip install -e '.[test]'

      - name: Tests
        run: .venv/bin/python -m pytest -n auto --dist loadfile -m "not vcan"  # the next step runs those, alone on vcan0

      - name: End-to-end tests on vcan0
        env:
          STAGERIG_REQUIRE_VCAN: "1"
        run: .venv/bin/python -m pytest -m vcan tests/test_vcan.py
