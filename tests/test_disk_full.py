"""A disk that fills in the middle of a run: one line, exit 3 (never a traceback, never exit 1,
which would read as a failed verdict), the rows measured until then kept, and `rig resume`
finishing the run once there is room."""

from __future__ import annotations

import errno

import can
import pytest

from drivers.errors import StageError
from drivers.router import FrameRouter
from rig.results import read_results
from tests.test_cli_inputs import rig_in_process

COUNT = 6


def no_space(*_):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_trace_writer_that_fails_is_named_as_such_and_keeps_its_cause():
    router = FrameRouter()
    full = OSError(errno.ENOSPC, "No space left on device")
    router.on_error(full)
    assert isinstance(router.error, StageError) and "trace file" in str(router.error)
    assert router.error.__cause__ is full
    router.on_error(can.CanOperationError("the adapter went away"))
    assert str(router.error).startswith("receiving from the CAN bus failed")


@pytest.mark.e2e  # starts a plant-sim
def test_a_full_disk_mid_run_is_one_line_exit_3_and_resume_finishes(capsys, monkeypatch, tmp_path):
    out = tmp_path / "run"
    written = []

    def fills_up(self, msg):  # the CAN trace's file fills the disk after a few frames
        written.append(msg)
        if len(written) > 30:
            no_space()
        return original(self, msg)

    original = can.ASCWriter.on_message_received
    monkeypatch.setattr(can.ASCWriter, "on_message_received", fills_up)
    args = ["random", "-o", f"count={COUNT}", "--controller", "smc-ft", "--rerun", "off"]
    code, lines = rig_in_process(capsys, "run", *args, "--out", out)
    lines = [line for line in lines if "━" not in line]  # the progress bar
    assert code == 3 and len(lines) == 1, lines
    assert "could not be written" in lines[0] and "No space left on device" in lines[0]
    assert f"rig resume {out}" in lines[0]
    kept = len(read_results(out))
    assert kept < COUNT

    monkeypatch.setattr(can.ASCWriter, "on_message_received", original)  # room again
    code, lines = rig_in_process(capsys, "resume", out, "--rerun", "off")
    assert code == 0, lines
    assert len(read_results(out)) == COUNT


def test_a_full_disk_outside_a_run_is_one_line_and_exit_3(capsys, monkeypatch, tmp_path):
    from rig import campaign

    def fills_up(*_):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "targets" / "part-0.parquet"))

    monkeypatch.setattr(campaign, "main", fills_up)
    code, lines = rig_in_process(capsys, "campaign", tmp_path / "spec.toml", "--out", tmp_path)
    assert code == 3 and len(lines) == 1, lines
    assert "part-0.parquet could not be written" in lines[0] and "No space left on device" in lines[0]


@pytest.mark.e2e  # starts a plant-sim, the second time
def test_a_disk_full_before_the_run_begins_leaves_the_folder_as_it_was(capsys, monkeypatch, tmp_path):
    from rig import runner

    out = tmp_path / "run"
    original = runner.RunSpec.save

    def half_saved(self, directory):
        (directory / runner.DIGEST_NAME).write_text(self.digest() + "\n")
        no_space()

    monkeypatch.setattr(runner.RunSpec, "save", half_saved)
    args = ["random", "-o", "count=2", "--controller", "smc-ft", "--rerun", "off", "--out", out]
    code, lines = rig_in_process(capsys, "run", *args)
    assert code == 3 and len(lines) == 1 and "No space left on device" in lines[0], lines
    assert [p.name for p in out.iterdir()] == []  # no half spec: the folder is as good as new

    monkeypatch.setattr(runner.RunSpec, "save", original)
    code, lines = rig_in_process(capsys, "run", *args)
    assert code == 0, lines


def test_the_bus_is_shut_down_even_when_a_trace_file_cannot_be_flushed():
    from drivers import StageClient

    class FullDisk(can.Listener):
        def on_message_received(self, msg):
            pass

        def stop(self):
            no_space()

    client = StageClient.open(interface="virtual", channel="disk-full-close")  # the client owns the bus
    bus = client.bus
    client.add_listener(FullDisk())
    with pytest.raises(OSError):
        client.close()
    assert bus._is_shutdown  # else python-can's __del__ warns and tries again, with a traceback


@pytest.mark.e2e  # starts a plant-sim
def test_resume_records_as_the_run_began(capsys, tmp_path):
    out = tmp_path / "run"
    code, _ = rig_in_process(capsys, "run", "random", "-o", "count=2", "--controller", "smc-ft", "--rerun", "off", "--out", out)
    assert code == 0
    code, lines = rig_in_process(capsys, "resume", out)
    assert code == 0, lines
    assert not list(out.glob("*.rrd"))  # begun with --rerun off: no recording to fill the disk with


# ---- a read-only disk: exit 3 saying so, and an archived run's report still read -------------------------
def read_only(*_args, **_kwargs):
    raise OSError(errno.EROFS, "Read-only file system")


def test_a_new_run_folder_on_a_read_only_disk_is_the_machines_exit_3(capsys, monkeypatch, tmp_path):
    from pathlib import Path

    monkeypatch.setattr(Path, "mkdir", read_only)
    for out in (["--out", tmp_path / "new"], []):  # --out, and the default runs/<time>-<plan>/
        code, lines = rig_in_process(capsys, "run", "random", "-o", "count=2", "--rerun", "off", *out)
        assert code == 3 and len(lines) == 1 and "Read-only file system" in lines[0], lines
        assert "once the file system is writable again" in lines[0] and "room" not in lines[0]


def test_a_full_disk_still_says_once_there_is_room(capsys, monkeypatch, tmp_path):
    from pathlib import Path

    monkeypatch.setattr(Path, "mkdir", lambda *_, **__: no_space())
    code, lines = rig_in_process(capsys, "run", "random", "-o", "count=2", "--rerun", "off", "--out", tmp_path / "new")
    assert code == 3 and len(lines) == 1 and "once there is room" in lines[0], lines


def _read_only_folder(monkeypatch, folder):
    """os.access as on a read-only mount (root included): no writing in `folder`."""
    import os

    access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: False if mode & os.W_OK and str(path) == str(folder)
                        else access(path, mode, **kw))


def test_the_report_of_a_run_on_a_read_only_disk_gives_its_verdict_and_writes_nothing(capsys, monkeypatch, tmp_path):
    from tests.test_run_dirs import random_run_dir

    run = random_run_dir(tmp_path / "archived", errors=[0.1, -0.4, 1.9])
    assert rig_in_process(capsys, "report", run)[0] == 0
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    _read_only_folder(monkeypatch, run)
    monkeypatch.setattr("rig.results.RunFolderLock.__enter__", read_only)  # what the lock would meet there
    code, lines = rig_in_process(capsys, "report", run)
    assert code == 0 and len(lines) == 1 and f"{run} is read-only: its report files are left as they are" in lines[0]
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


def test_the_read_only_report_prints_the_report_and_exits_by_its_verdict(capsys, monkeypatch, tmp_path):
    from rig import cli
    from tests.test_run_dirs import random_run_dir

    run = random_run_dir(tmp_path / "failed", errors=[0.1, -0.4, 2.5])  # 2.5 um: outside +-2 um
    _read_only_folder(monkeypatch, run)
    with pytest.raises(SystemExit) as done:
        cli.main(["report", str(run)])
    printed = capsys.readouterr()
    assert done.value.code == 1 and printed.out.startswith("# random: FAIL (spec, +-2 um)")
    assert "is read-only" in printed.err and not (run / "summary.json").exists() and not (run / "rig.lock").exists()
