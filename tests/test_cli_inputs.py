"""Bad input to `rig`: one line, the documented exit code, no traceback, nothing left behind.
None of these needs a stage: they all fail before one would start (or, for the unreachable
station, when its CAN adapter cannot be opened)."""

from __future__ import annotations

import json
import math
import signal
import socket
import string

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig import cli, runner
from rig.station import Station, StationError
from rig.testing import ROOT, run_rig
from test_plans import find_plan, installed_plans
from test_plans.options import COMMON, GAINS, OptionError


def rig_in_process(capsys, *args) -> tuple[int, list[str]]:
    """`rig ARGS` in this process: (exit code, the lines it printed to stderr)."""
    previous = signal.getsignal(signal.SIGTERM)
    try:
        with pytest.raises(SystemExit) as done:
            cli.main([str(a) for a in args])
    finally:
        signal.signal(signal.SIGTERM, previous)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return done.value.code, [line for line in err.splitlines() if line.strip()]


def station_file(tmp_path, text: str):
    path = tmp_path / "station.toml"
    path.write_text(text)
    return path


GOOD_STATION = '[can]\ninterface = "slcan"\nchannel = "/dev/rig-no-such-adapter"\n[telemetry]\nport = "/dev/rig-no-such-port"\n'

BAD_RUNS = {
    "count 0": (["random", "-o", "count=0"], "count"),
    "count -5": (["random", "-o", "count=-5"], "count"),
    "count abc": (["random", "-o", "count=abc"], "count"),
    "count 1e9": (["random", "-o", "count=1e9"], "1..100000"),
    "count huge": (["random", "-o", "count=1000000000"], "1..100000"),
    "no such plan": (["nosuchplan"], "nosuchplan"),
    "seed -1": (["random", "--seed", "-1", "-o", "count=2"], "seed"),
    "seed 2**64 as text": (["random", "--seed", "2**64"], "--seed"),
    "seed 2**64": (["random", "--seed", str(2**64)], "seed"),
    "max-multiple 0": (["fig11", "-o", "max_multiple=0"], "max_multiple"),
    "max-multiple 251": (["fig11", "-o", "max_multiple=251"], "1..250"),
    "no controller": (["random", "--controller", ","], "controller"),
    "controller twice": (["random", "--controller", "smc,smc"], "twice"),
    "unknown controller": (["random", "--controller", "lqr"], "lqr"),
    "tolerance 0": (["random", "-o", "tolerance_um=0"], "tolerance_um"),
    "tolerance nan": (["random", "-o", "tolerance_um=nan"], "tolerance_um"),
    "tolerance with an underscore": (["random", "-o", "tolerance_um=1_0"], "not '1_0'"),  # Python's 10, no lab's
    "no cases": (["tile-scan", "-o", "cases=,"], "cases"),
    "case V": (["tile-scan", "-o", "cases=I,V"], "'I,V'"),  # there are cases I-IV
    "option of another plan": (["fig11", "-o", "count=3"], "no option count"),
    "option without a value": (["random", "-o", "count"], "KEY=VALUE"),
    "option without a key": (["random", "-o", "=3"], "KEY=VALUE"),
    "one smc gain alone": (["random", "-o", "smc.mu=1.1"], "smc.p1"),
    "profile beyond the frame": (["random", "-o", "profile.accel=9", "-o", "profile.vmax=0.01"], "profile.accel"),
    # the firmware's ranges (docs/protocol.md), narrower than the frames': refused before anything starts
    "vmax beyond the firmware's": (["random", "-o", "profile.accel=0.5", "-o", "profile.vmax=0.15"], "profile.vmax"),
    "accel beyond the firmware's": (["random", "-o", "profile.accel=6", "-o", "profile.vmax=0.024"], "profile.accel"),
    "vmax under the firmware's": (["random", "-o", "profile.accel=0.5", "-o", "profile.vmax=1e-6"], "profile.vmax"),
    "smc p1 negative": (["random", "-o", "smc.p1=-1", "-o", "smc.p2=0.0077", "-o", "smc.mu=1.068", "-o", "smc.d=20e-6"],
                        "smc.p1 must be a number above 0"),
    "smc d zero": (["random", "-o", "smc.p1=1", "-o", "smc.p2=0.0077", "-o", "smc.mu=1.068", "-o", "smc.d=0"], "smc.d"),
    "pid ki zero": (["random", "--controller", "pid", "-o", "pid.kp=0.45", "-o", "pid.ki=0", "-o", "pid.kd=0.7"],
                    "pid.ki must be a number above 0"),
    "pid kd negative": (["random", "--controller", "pid", "-o", "pid.kp=0.45", "-o", "pid.ki=0.001", "-o", "pid.kd=-0.7"],
                        "pid.kd"),
    "bad rerun mode": (["random", "--rerun", "sometimes"], "--rerun"),
    "rerun connect to no URL": (["random", "-o", "count=5", "--rerun", "connect=garbage"], "--rerun connect=garbage"),
    "rerun connect, bad IPv6": (["random", "--rerun", "connect=rerun+http://[::1:9876/proxy"], "--rerun connect="),
    "rerun connect, port 0": (["random", "--rerun", "connect=rerun+http://127.0.0.1:0/proxy"], "1..65535"),
    "rerun connect, port 70000": (["random", "--rerun", "connect=rerun+http://127.0.0.1:70000/proxy"], "--rerun connect="),
    "rerun connect without /proxy": (["random", "--rerun", "connect=rerun+http://127.0.0.1:9876"], "/proxy"),
    "rerun connect, http": (["random", "--rerun", "connect=http://127.0.0.1:9876/proxy"], "rerun+http://"),
    "rerun serve port 70000": (["random", "-o", "count=5", "--rerun", "serve=127.0.0.1:70000"], "1..65535"),
    "rerun serve port 0": (["random", "--rerun", "serve=127.0.0.1:0"], "1..65535"),
    "rerun serve port text": (["random", "--rerun", "serve=127.0.0.1:http"], "1..65535"),
    "rerun serve port a superscript digit": (["random", "--rerun", "serve=127.0.0.1:\u00b2"], "the port must be a number"),
    "unit number a superscript digit": (["random", "--unit", "campaign.toml:\u00b2"], "--unit takes SPEC.toml:N"),
    "rerun serve, IPv6 port 99999": (["random", "--rerun", "serve=[::1]:99999"], "1..65535"),
    "rerun serve, unclosed IPv6": (["random", "--rerun", "serve=[::1:9876"], "brackets"),
    "rerun serve, no such host": (["random", "--rerun", "serve=rig-no-such-host.invalid:9876"], "does not resolve"),
    "unknown flag": (["random", "--bogus"], "--bogus"),
    "an option given twice": (["random", "-o", "count=5", "-o", "count=6"], "given twice"),
    "an empty controller": (["random", "--controller", ""], "no controller given"),
    "only commas for controllers": (["random", "--controller", ", ,"], "no controller given"),
    # plant-sim's own arguments, checked before anything starts (not its usage text, a traceback and exit 3)
    "plant-sim flag unknown": (["random", "--plant-sim-arg=--bogus"], "plant-sim would refuse --bogus"),
    "plant-sim speed": (["random", "--plant-sim-arg=--speed=fast"], "plant-sim would refuse --speed=fast"),
    "plant-sim parameter unknown": (["random", '--plant-sim-arg=--params-json={"friction.Fcc": 1}'], "'friction.Fcc'"),
    "plant-sim resistance 0": (["random", '--plant-sim-arg=--params-json={"motor.R": 0}'], "motor.R must be > 0"),
    "plant-sim drop rate 1": (["random", "--plant-sim-arg=--drop-rate=1"], "--drop-rate must be in [0, 1)"),
}


@pytest.mark.parametrize("args, says", BAD_RUNS.values(), ids=BAD_RUNS)
def test_bad_run_arguments_are_one_line_and_exit_2(capsys, tmp_path, args, says):
    code, lines = rig_in_process(capsys, "run", *args, "--out", tmp_path / "out")
    assert code == 2
    assert len(lines) == 1 and says in lines[0], lines
    assert not (tmp_path / "out").exists()


BAD_STATIONS = {
    "wrong type": ('[can]\ninterface = "slcan"\nbitrate = "fast"\n[telemetry]\nport = "/dev/x"\n', "[can] bitrate"),
    "bool for an integer": ('[can]\nbitrate = true\n[telemetry]\nport = "/dev/x"\n', "[can] bitrate"),
    "unknown key": ('[can]\ninterface = "slcan"\nspeed = 3\n[telemetry]\nport = "/dev/x"\n', "[can] speed"),
    "unknown top key": ('nmae = "x"\n[telemetry]\nport = "/dev/x"\n', "nmae"),
    "unknown table": ('[telemetry]\nport = "/dev/x"\n[motors]\nx = 1\n', "[motors]"),
    "not a table": ('can = "slcan"\n[telemetry]\nport = "/dev/x"\n', "can must be a table"),
    "no such interface": ('[can]\ninterface = "canfly"\n[telemetry]\nport = "/dev/x"\n', "canfly"),
    "bitrate 0": ('[can]\nbitrate = 0\n[telemetry]\nport = "/dev/x"\n', "bitrate"),
    "no telemetry port": ('[can]\ninterface = "slcan"\n', "port"),
    "bad reference": ('[telemetry]\nport = "/dev/x"\n[reference]\nsource = "laser"\n', "laser"),
    "half a gain table": ('[telemetry]\nport = "/dev/x"\n[controller]\npid = { kp = 0.2 }\n', "ki"),
    "unknown gain": ('[telemetry]\nport = "/dev/x"\n[controller]\npid = { kp = 0.2, ki = 0.001, kd = 1, kz = 3 }\n', "pid.kz"),
    "gain as text": ('[telemetry]\nport = "/dev/x"\n[controller]\npid = { kp = "a", ki = 0.001, kd = 1 }\n', "pid.kp"),
    "ki 0, which the firmware refuses": ('[telemetry]\nport = "/dev/x"\n[controller]\npid = { kp = 0.45, ki = 0, kd = 0.7 }\n',
                                         "[controller] option pid.ki must be a number above 0"),
    "vmax beyond the firmware's": ('[telemetry]\nport = "/dev/x"\n[controller]\nprofile = { accel = 0.5, vmax = 0.15 }\n',
                                   "[controller] option profile.vmax"),
    "not TOML": ("[can\n", "station file"),
    "soft limit as text": ('[telemetry]\nport = "/dev/x"\n[stage]\nsoft_limit_mm = "wide"\n', "[stage] soft_limit_mm"),
    "soft limit 0": ('[telemetry]\nport = "/dev/x"\n[stage]\nsoft_limit_mm = 0\n', "[stage] soft_limit_mm"),
    "soft limit nan": ('[telemetry]\nport = "/dev/x"\n[stage]\nsoft_limit_mm = nan\n', "[stage] soft_limit_mm"),
}


@pytest.mark.parametrize("text, says", BAD_STATIONS.values(), ids=BAD_STATIONS)
def test_bad_station_files_are_one_line_naming_the_key_and_exit_2(capsys, tmp_path, text, says):
    code, lines = rig_in_process(capsys, "run", "random", "--station", station_file(tmp_path, text), "--out", tmp_path / "out")
    assert code == 2
    assert len(lines) == 1 and says in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_a_missing_station_file_is_bad_usage(capsys, tmp_path):
    code, lines = rig_in_process(capsys, "run", "random", "--station", tmp_path / "none.toml")
    assert code == 2 and len(lines) == 1 and "does not exist" in lines[0]


def test_the_station_file_sets_typed_fields_and_gains(tmp_path):
    station = Station.load(station_file(tmp_path, GOOD_STATION + 'baudrate = 115200\n[can.options]\ntty_baudrate = 2000000\n'
                                        '[controller]\nsmc = { p1 = 1, p2 = 0.0077, mu = 1.1, d = 2e-5 }\n'))
    assert station.can == {"interface": "slcan", "channel": "/dev/rig-no-such-adapter", "tty_baudrate": 2000000}
    assert station.telemetry_baudrate == 115200
    assert station.controller == {"smc.p1": 1.0, "smc.p2": 0.0077, "smc.mu": 1.1, "smc.d": 2e-5}
    assert all(isinstance(v, float) for v in station.controller.values())
    assert station.soft_limit_mm is None  # not given: the stage's own (see rig.connection)
    assert Station.load(station_file(tmp_path, GOOD_STATION + "[stage]\nsoft_limit_mm = 30\n")).soft_limit_mm == 30.0


@pytest.mark.parametrize("out", [None, "new"])
def test_an_unreachable_station_is_one_line_exit_3_and_leaves_no_run_folder(capsys, tmp_path, monkeypatch, out):
    monkeypatch.chdir(tmp_path)
    args = ["run", "random", "-o", "count=2", "--rerun", "off", "--station", station_file(tmp_path, GOOD_STATION)]
    code, lines = rig_in_process(capsys, *args, *(["--out", tmp_path / out] if out else []))
    assert code == 3
    assert len(lines) == 1 and "cannot reach the stage" in lines[0] and "rig-no-such-adapter" in lines[0], lines
    assert not (tmp_path / "new").exists()
    assert not any((tmp_path / "runs").glob("*")) if (tmp_path / "runs").exists() else True


@pytest.mark.e2e
def test_the_shipped_example_station_without_its_adapter_is_one_line_and_exit_3(tmp_path):
    done = run_rig("run", "random", "-o", "count=2", "--rerun", "off", "--station", "docs/station.example.toml",
               "--out", str(tmp_path / "out"))
    assert done.returncode == 3, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.e2e
def test_bad_input_exits_2_in_a_real_process_too(tmp_path):
    done = run_rig("run", "random", "-o", "count=0", "--rerun", "off", "--out", str(tmp_path / "o"))
    assert done.returncode == 2 and "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1


# --out: a folder that is new, empty or this same run; nothing else

def test_out_at_a_regular_file(capsys, tmp_path):
    (tmp_path / "f").write_text("mine")
    code, lines = rig_in_process(capsys, "run", "random", "-o", "count=2", "--out", tmp_path / "f")
    assert code == 2 and len(lines) == 1 and "is a file" in lines[0]
    assert (tmp_path / "f").read_text() == "mine"


@pytest.mark.parametrize("where", ["under-a-file/run", "/proc/rig-cannot-write-here"])
def test_out_where_no_folder_can_be_made(capsys, tmp_path, where):
    (tmp_path / "under-a-file").write_text("")
    code, lines = rig_in_process(capsys, "run", "random", "-o", "count=2", "--out", tmp_path / where)
    assert code == 2 and len(lines) == 1 and "cannot make the run folder" in lines[0]


def test_out_holding_stale_results_but_no_run_is_refused(capsys, tmp_path):
    stale = tmp_path / "stale"
    stale.mkdir()
    (stale / "results.csv").write_text("plan,controller\nrandom,smc-ft\n")
    code, lines = rig_in_process(capsys, "run", "random", "-o", "count=2", "--seed", "1", "--out", stale)
    assert code == 2 and len(lines) == 1 and "not empty" in lines[0]
    assert sorted(p.name for p in stale.iterdir()) == ["results.csv"]


def test_out_holding_another_run_is_refused(capsys, tmp_path):
    spec = runner.RunSpec("random", ["smc-ft"], 0, runner.plan_options("random", {"count": 3}))
    spec.save(tmp_path)
    before = (tmp_path / "run.json").read_text()
    code, lines = rig_in_process(capsys, "run", "random", "-o", "count=3", "--seed", "1", "--out", tmp_path)
    assert code == 2 and len(lines) == 1 and "rig resume" in lines[0]
    assert (tmp_path / "run.json").read_text() == before


# the options, property-based: they parse to valid typed values or raise the rig's clean error

def _check_parsed(plan: str, options: dict) -> None:
    known = find_plan(plan).options | GAINS
    for name, value in options.items():
        spec = known.get(name) or COMMON[name]
        assert isinstance(value, spec.kind) and not isinstance(value, bool)
        if spec.kind is not str:
            assert spec.low <= value <= spec.high and math.isfinite(value)


KEYS = st.sampled_from(sorted({k for p in installed_plans().values() for k in p.options} | set(GAINS) | {"telemetry_divider", "x"}))
VALUES = st.one_of(st.text(alphabet=string.printable, max_size=12), st.integers().map(str),
                   st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(), st.floats(), st.booleans())


@settings(max_examples=400, deadline=None)
@given(plan=st.sampled_from(sorted(installed_plans())), pairs=st.dictionaries(KEYS, VALUES, max_size=4))
def test_any_option_values_parse_to_valid_typed_options_or_a_clean_error(plan, pairs):
    try:
        options = runner.plan_options(plan, pairs)
    except OptionError as err:
        assert str(err) and "\n" not in str(err)
        return
    _check_parsed(plan, options)
    assert find_plan(plan).total_steps(options) >= 1  # never a vacuous plan


@settings(max_examples=200, deadline=None)
@given(pairs=st.lists(st.text(alphabet=string.printable, max_size=20), max_size=4))
def test_any_command_line_option_text_parses_or_is_a_clean_error(pairs):
    try:
        options = runner.plan_options("random", cli.option_pairs(pairs))
    except OptionError as err:
        assert str(err)
        return
    _check_parsed("random", options)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, dict):
        return "{ " + ", ".join(f'"{k}" = {_toml(v)}' for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return json.dumps(value) if isinstance(value, str) else str(value)


SCALARS = st.one_of(st.text(alphabet=string.ascii_letters + "/._-", max_size=10), st.integers(-10, 10**8),
                    st.floats(), st.booleans())
STATION_KEYS = st.sampled_from(["interface", "channel", "bitrate", "fd", "port", "baudrate", "source", "name", "p1", "kp",
                                "smc", "pid", "profile", "accel", "vmax", "speed"])
TABLE = st.dictionaries(STATION_KEYS, st.one_of(SCALARS, st.dictionaries(STATION_KEYS, SCALARS, max_size=4)), max_size=4)


@settings(max_examples=300, deadline=None)
@given(data=st.dictionaries(st.sampled_from(["can", "telemetry", "reference", "controller", "name", "motors"]),
                            st.one_of(SCALARS, TABLE), max_size=5))
def test_any_station_file_loads_to_typed_fields_or_a_clean_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("station") / "s.toml"
    path.write_text("".join(f'"{k}" = {_toml(v)}\n' for k, v in data.items()))
    try:
        station = Station.load(path)
    except StationError as err:
        assert str(err).startswith(f"station file {path}")
        return
    assert isinstance(station.name, str) and isinstance(station.telemetry_baudrate, int)
    assert station.reference in ("telemetry", "encoder")
    assert station.telemetry_port is None or isinstance(station.telemetry_port, str)
    assert all(isinstance(v, float) for v in station.controller.values())


def test_the_example_station_files_controller_table_loads_when_uncommented(tmp_path):
    text = (ROOT / "docs" / "station.example.toml").read_text()
    text = "\n".join(line[2:] if line.startswith(("# [controller]", "# smc", "# pid", "# profile")) else line
                     for line in text.splitlines())
    station = Station.load(station_file(tmp_path, text))
    assert station.controller["smc.mu"] == 1.068 and station.controller["profile.vmax"] == 0.024
    assert len(station.controller) == 9


# ---- the other commands' arguments --------------------------------------------------------------
@pytest.mark.parametrize("command", [["run", "random", "-o", "count=2", "--rerun", "off"], ["resume"], ["compare"]])
def test_junit_at_a_folder_is_refused_before_anything_runs(capsys, tmp_path, command):
    folder = tmp_path / "reports"
    folder.mkdir()
    where = {"run": ["--out", tmp_path / "out"], "resume": [tmp_path / "out"], "compare": [tmp_path / "a", tmp_path / "b"]}
    code, lines = rig_in_process(capsys, *command, *where[command[0]], "--junit", folder)
    assert code == 2 and len(lines) == 1 and f"--junit {folder} is a folder" in lines[0], lines
    assert not (tmp_path / "out").exists() and not any(folder.iterdir())


def two_runs(tmp_path):
    from tests.test_run_dirs import random_run_dir

    a = random_run_dir(tmp_path / "a", errors=[0.1, -0.4, 1.9])
    return a, random_run_dir(tmp_path / "b", errors=[0.3, 1.2, -1.0])


@pytest.mark.parametrize("alpha", ["2", "0", "1", "-0.01", "nan", "inf"])
def test_compare_alpha_outside_0_to_1_is_one_line_and_exit_2(capsys, tmp_path, alpha):
    a, b = two_runs(tmp_path)
    code, lines = rig_in_process(capsys, "compare", a, b, "--alpha", alpha)
    assert code == 2 and len(lines) == 1 and "--alpha is a significance level between 0 and 1" in lines[0], lines


def test_compare_takes_an_alpha_inside_0_to_1(capsys, tmp_path):
    a, b = two_runs(tmp_path)
    code, _ = rig_in_process(capsys, "compare", a, b, "--alpha", "0.05")
    assert code == 0


@pytest.mark.parametrize("ports, says", [(["--port", "99999"], "--port"), (["--port", "0"], "--port"),
                                         (["--grpc-port", "70000"], "--grpc-port"),
                                         (["--port", "9000", "--grpc-port", "9000"], "must differ")])
def test_view_web_ports_out_of_range_are_one_line_and_exit_2(capsys, tmp_path, ports, says):
    code, lines = rig_in_process(capsys, "view", tmp_path, "--web", *ports)
    assert code == 2 and len(lines) == 1 and says in lines[0], lines


def test_view_web_on_a_port_something_listens_on_is_one_line_and_exit_2(capsys, tmp_path):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, lines = rig_in_process(capsys, "view", tmp_path, "--web", "--port", str(port))
    assert code == 2 and len(lines) == 1 and f"--port {port}" in lines[0] and "listens there" in lines[0], lines


# ---- the names the system cannot take, and --rerun's addresses, before anything is created -------------
@pytest.mark.parametrize("command", ["run", "resume", "junit"])
def test_a_file_name_too_long_is_a_bad_argument_not_the_machines(capsys, tmp_path, command):
    long = tmp_path / ("a" * 300)  # beyond NAME_MAX (255): the system cannot even look for it
    args = {"run": ["run", "random", "-o", "count=2", "--rerun", "off", "--out", long],
            "resume": ["resume", long],
            "junit": ["run", "random", "-o", "count=2", "--rerun", "off", "--out", tmp_path / "out", "--junit", long]}
    code, lines = rig_in_process(capsys, *args[command])
    assert code == 2 and len(lines) == 1 and "File name too long" in lines[0], lines
    assert list(tmp_path.iterdir()) == []


def _listening() -> socket.socket:
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    return taken


@pytest.mark.parametrize("given", [True, False])  # serve=127.0.0.1:PORT, and plain serve on its default port
def test_rerun_serve_on_a_port_something_listens_on_is_refused_before_anything_is_made(capsys, tmp_path, monkeypatch, given):
    from rig import rerun_address

    with _listening() as taken:
        port = taken.getsockname()[1]
        if not given:
            monkeypatch.setattr(rerun_address, "SERVE_PORT", port)
        rerun = f"serve=127.0.0.1:{port}" if given else "serve"
        code, lines = rig_in_process(capsys, "run", "random", "-o", "count=5", "--out", tmp_path / "out", "--rerun", rerun)
    assert code == 2 and len(lines) == 1, lines
    assert f"--rerun serve=127.0.0.1:{port}: cannot listen there" in lines[0] and "listens there already" in lines[0]
    assert not (tmp_path / "out").exists()


def test_rerun_serve_takes_an_ipv6_address_in_brackets():
    from rig.rerun_address import serve_address, serve_url

    assert serve_address("[::1]:9877") == ("::1", 9877) and serve_address("::1") == ("::1", 9876)
    assert serve_address(None) == ("127.0.0.1", 9876) and serve_address("0.0.0.0") == ("0.0.0.0", 9876)
    assert serve_url("::1", 9877) == "rerun+http://[::1]:9877/proxy"


def test_a_rerun_server_that_cannot_start_after_all_is_one_line_exit_3_and_leaves_no_run_folder(capsys, tmp_path, monkeypatch):
    # the port taken between the rig's check and the start (the check let through): Rerun's "Failed to listen"
    monkeypatch.setattr(cli, "check_can_serve", lambda host, port: None)
    with _listening() as taken:
        port = taken.getsockname()[1]
        code, lines = rig_in_process(capsys, "run", "random", "-o", "count=5", "--out", tmp_path / "out",
                                     "--rerun", f"serve=127.0.0.1:{port}")
    assert code == 3 and len(lines) == 1, lines
    assert lines[0].startswith(f"rig: the Rerun recording could not start (--rerun serve=127.0.0.1:{port})"), lines
    assert "rig resume" not in lines[0]  # nothing was measured, and the folder is gone
    assert not (tmp_path / "out").exists()


def test_a_viewer_url_rerun_refuses_after_all_is_the_users_one_line_exit_2(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(cli, "check_connect_url", lambda url: url)  # as if the rig's check had let it through
    code, lines = rig_in_process(capsys, "run", "random", "-o", "count=5", "--out", tmp_path / "out",
                                 "--rerun", "connect=garbage")
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("rig: --rerun connect=garbage: Rerun cannot use this URL"), lines
    assert not (tmp_path / "out").exists()


def test_the_gain_and_profile_ranges_are_the_firmwares():
    from plant_sim.model.firmware.commands import Rejected, set_pid, set_smc
    from plant_sim.model.params import ProfileParams

    accepts = ProfileParams()
    assert (GAINS["profile.accel"].low, GAINS["profile.accel"].high) == accepts.accel_range == (1e-3, 5.0)
    assert (GAINS["profile.vmax"].low, GAINS["profile.vmax"].high) == accepts.vmax_range == (1e-5, 0.1)
    rec = {}
    for smc in ([1.0, 0.0077, 1.068, 20e-6], [1e9] * 4):
        set_smc(rec, *[GAINS[f"smc.{p}"].parse(f"smc.{p}", v) for p, v in zip(("p1", "p2", "mu", "d"), smc)], 0.6, 102e-6)
    set_pid(rec, *[GAINS[f"pid.{p}"].parse(f"pid.{p}", v) for p, v in zip(("kp", "ki", "kd"), (0.0, 1e-9, 0.0))])
    for name, value in [("smc.p1", 0.0), ("smc.d", -1e-6), ("pid.ki", 0.0), ("pid.kp", -0.1)]:
        with pytest.raises(OptionError, match=name):
            GAINS[name].parse(name, value)
    with pytest.raises(Rejected):  # what the rig now refuses, the firmware refused
        set_pid(rec, 0.45, 0.0, 0.7)


def test_an_out_folder_with_a_line_break_is_refused_in_one_line(capsys, tmp_path):
    out = tmp_path / "week\n51"
    code, lines = rig_in_process(capsys, "run", "random", "--rerun", "off", "--out", out)
    assert code == 2 and len(lines) == 1 and "control character" in lines[0], lines
    assert list(tmp_path.iterdir()) == []


def test_a_name_with_control_characters_cannot_forge_a_line_of_the_rigs(capsys, tmp_path):
    forged = tmp_path / "x\nrig: random: spec pass, exit 0\x1b]0;pwned\x07"
    code, lines = rig_in_process(capsys, "report", forged)
    assert code == 2 and len(lines) == 1, lines
    assert "\\nrig: random: spec pass" in lines[0] and "\\x1b]0;pwned\\x07" in lines[0], lines


def test_a_seed_that_disagrees_with_the_units_is_refused(capsys, tmp_path):
    """--unit replays a campaign's unit, its seed included: another --seed given with it is one of
    the two mistaken, and which one the rig cannot tell."""
    from rig.campaign import CampaignSpec

    spec = tmp_path / "campaign.toml"
    spec.write_text('seed = 1\nunits = 2\n[plans.random]\ncount = 3\n[vary]\n"friction.Fc" = { dist = "tolerance", pct = 10 }\n')
    seed = CampaignSpec.load(spec).unit(1)["seed"]
    code, lines = rig_in_process(capsys, "run", "random", "--unit", f"{spec}:1", "--seed", seed + 1, "--out", tmp_path / "out")
    assert code == 2 and len(lines) == 1 and f"--seed {seed + 1} and --unit" in lines[0] and "disagree" in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_parameters_beside_a_units_are_refused(capsys, tmp_path):
    """A unit's parameters reach plant-sim as --params-json: another given with them would be
    dropped (plant-sim takes the last), so the run would not be on the stage asked for."""
    spec = tmp_path / "campaign.toml"
    spec.write_text('seed = 1\nunits = 2\n[plans.random]\ncount = 3\n[vary]\n"friction.Fc" = { dist = "tolerance", pct = 10 }\n')
    code, lines = rig_in_process(capsys, "run", "random", "--unit", f"{spec}:1", '--plant-sim-arg=--params-json={"friction.Fc": 3.0}',
                                 "--out", tmp_path / "out")
    assert code == 2 and len(lines) == 1 and "clash" in lines[0] and "--params-json" in lines[0], lines
    assert not (tmp_path / "out").exists()
