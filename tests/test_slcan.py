"""drivers.slcan.SlcanBus: python-can's slcan bus, reading whole lines at once."""

from __future__ import annotations

import os
import select
import time

import pytest

from drivers.slcan import SlcanBus


@pytest.fixture
def adapter():
    """(the bus on a pty, the fd of the pty's other end: the adapter's side)."""
    ours, theirs = os.openpty()
    bus = SlcanBus(os.ttyname(theirs), bitrate=1_000_000, sleep_after_open=0)
    while select.select([ours], [], [], 0.1)[0]:  # the bus's own opening commands, however many writes they took
        os.read(ours, 1024)
    yield bus, ours
    bus.shutdown()
    os.close(ours)
    os.close(theirs)


def test_frames_that_come_together_or_in_pieces_are_each_received(adapter):
    bus, port = adapter
    os.write(port, b"t1232AABB\rt7FF0\r\at12")  # two frames, an error (BEL), half a frame
    first, second = bus.recv(1.0), bus.recv(1.0)
    assert (first.arbitration_id, bytes(first.data)) == (0x123, b"\xaa\xbb")
    assert (second.arbitration_id, second.dlc) == (0x7FF, 0)
    assert bus.recv(0.05) is None  # the BEL is no frame, and half a frame is not one yet
    os.write(port, b"4411223344\r")
    third = bus.recv(1.0)
    assert (third.arbitration_id, bytes(third.data)) == (0x124, b"\x11\x22\x33\x44")


def test_a_quiet_port_times_out_and_sends_still_go(adapter):
    bus, port = adapter
    started = time.monotonic()
    assert bus.recv(0.2) is None
    assert 0.15 < time.monotonic() - started < 1.0
    import can

    bus.send(can.Message(arbitration_id=0x321, data=b"\x01", is_extended_id=False))
    assert os.read(port, 64) == b"t321101\r"


def test_read_now_takes_what_waits_says_nothing_when_nothing_does_and_raises_once_the_other_end_hangs_up():
    import select

    import serial

    from drivers.port_read import read_now

    master, slave = os.openpty()
    port = serial.Serial(os.ttyname(slave), timeout=0)
    try:
        assert read_now(port) == b""
        os.write(master, b"t1238\r" * 1000)
        taken = b""
        while select.select([port.fileno()], [], [], 0.5)[0] and len(taken) < 6000:
            taken += read_now(port, ready=True)
        assert taken == b"t1238\r" * 1000
        os.close(master)
        os.close(slave)
        master = slave = -1
        assert select.select([port.fileno()], [], [], 1.0)[0]
        with pytest.raises(serial.SerialException):
            read_now(port, ready=True)
    finally:
        port.close()
        for fd in (master, slave):
            if fd >= 0:
                os.close(fd)



def test_frames_sent_together_go_in_one_write_in_order_and_a_send_after_goes_alone(adapter, monkeypatch):
    import can

    bus, port = adapter
    writes = []
    real_write = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: writes.append(bytes(data)) or real_write(fd, data))
    bus.send_all([can.Message(arbitration_id=0x100 + i, data=bytes([i]), is_extended_id=False) for i in range(3)])
    bus.send(can.Message(arbitration_id=0x321, data=b"\x01", is_extended_id=False))
    assert writes == [b"t100100\rt101101\rt102102\r", b"t321101\r"]  # one system call (one wake-up) for the three
    assert os.read(port, 1024) == b"".join(writes)


def test_a_send_the_port_cannot_take_at_once_waits_for_room_and_arrives_whole(adapter):
    import threading

    import can

    bus, port = adapter
    frame = can.Message(arbitration_id=0x321, data=b"\x01\x02\x03\x04\x05\x06\x07\x08", is_extended_id=False)
    line = b"t32180102030405060708\r"
    sent, stop = 0, threading.Event()

    def send_until_full():  # sends block once the pty is full; the reader below drains it later
        nonlocal sent
        while not stop.is_set() and sent < 20_000:
            bus.send(frame)
            sent += 1

    sender = threading.Thread(target=send_until_full, daemon=True)
    sender.start()
    time.sleep(0.5)
    blocked_at = sent
    assert sender.is_alive() and blocked_at < 20_000  # the pty took what it holds, and the send waits for room
    stop.set()
    got = b""
    deadline = time.monotonic() + 10
    os.set_blocking(port, False)  # (the deadline holds even if a frame were lost)
    while (sender.is_alive() or len(got) < sent * len(line)) and time.monotonic() < deadline:
        try:
            got += os.read(port, 1 << 16)
        except BlockingIOError:
            time.sleep(0.01)
    sender.join(5)
    assert not sender.is_alive()
    assert got == line * sent  # every frame whole and in order, the one that waited for room too


def test_a_send_that_finds_no_room_within_its_timeout_raises(adapter):
    import can

    import serial

    bus, port = adapter
    frame = can.Message(arbitration_id=0x321, data=b"\x01\x02\x03\x04\x05\x06\x07\x08", is_extended_id=False)
    started = time.monotonic()
    with pytest.raises(can.CanOperationError, match="Could not write to serial device") as raised:
        for _ in range(100_000):  # nobody reads: the pty fills, then a send times out
            bus.send(frame, timeout=0.2)
    assert isinstance(raised.value.__cause__, serial.SerialTimeoutException)
    assert time.monotonic() - started < 30
    os.set_blocking(port, False)
    while True:  # room again for the bus's closing command
        try:
            os.read(port, 1 << 16)
        except BlockingIOError:
            break
