"""A Lawicel/slcan USB-CAN adapter (a CANable, say) played on a pseudo-tty, so the host
uses python-can's stock `slcan` interface on it: can.Bus(interface="slcan", channel=path).

ASCII commands ending in CR; OK is CR, an error is BELL (0x07):
    O / L / C           open / open listen-only / close the channel
    S0..S8, sxxyy       bit rate (while closed; the simulated bus takes any)
    tiiildd.., Tiiiiiiiildd.., riiil, Riiiiiiiil   transmit (answered z / Z)
    V, v, N, F          version, firmware version, serial number, status flags
    Z0/Z1               timestamps off/on (4 hex digits, ms modulo 60000, after the data)
    X, M, m, W, U, Q, E, empty line   accepted and ignored
Frames from the bus reach the host as t/T/r/R lines while the channel is open.
"""

from __future__ import annotations

import time

import can

from .pty_port import PtyPort

OK, ERROR = b"\r", b"\a"
_REPLIES = {"V": b"V1013\r", "v": b"vSTAGERIG\r", "F": b"F00\r"}
_IGNORED = set("XMmWUQE")


def frame_line(msg: can.Message, timestamps: bool = False) -> bytes:
    """The slcan line of a received frame."""
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    body = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    stamp = f"{int(time.monotonic() * 1000) % 60000:04X}" if timestamps else ""
    return (head + body + stamp).encode() + OK


def parse_frame(line: str) -> can.Message | None:
    """The frame of a t/T/r/R command, or None if the line is malformed."""
    kind = line[0]
    extended, remote = kind in "TR", kind in "rR"
    id_len = 8 if extended else 3
    try:
        arbitration_id = int(line[1:1 + id_len], 16)
        dlc = int(line[1 + id_len])
        hex_data = line[2 + id_len:]
        if len(line[1:1 + id_len]) != id_len or dlc > 8:
            return None
        if remote:
            data = b""
            if hex_data:
                return None
        else:
            if len(hex_data) != 2 * dlc:
                return None
            data = bytes.fromhex(hex_data)
    except (ValueError, IndexError):
        return None
    if arbitration_id >= (1 << 29 if extended else 1 << 11):
        return None
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, is_remote_frame=remote,
                       dlc=dlc, data=data, timestamp=time.time())


class SlcanAdapter:
    def __init__(self, serial_number: str = "0001"):
        self.port = PtyPort(backlog_limit=1 << 14)
        self.serial_number = serial_number
        self.is_open = False
        self.listen_only = False
        self.timestamps = False
        self._pending = b""

    @property
    def path(self) -> str:
        return self.port.path

    def receive(self) -> list[can.Message]:
        """Read what the host wrote: run its commands, return the frames it transmits."""
        data = self._pending + self.port.read()
        *lines, self._pending = data.split(b"\r")
        if len(self._pending) > 64:  # no command is this long: garbage without CR
            self._pending = b""
            self.port.write(ERROR)
        sent, replies = [], []
        for raw in lines:
            reply, frame = self._command(raw.decode("ascii", "replace").lstrip("\n"))
            replies.append(reply)
            if frame is not None:
                sent.append(frame)
        if replies:
            self.port.write(b"".join(replies))  # one write: each costs a system call
        return sent

    def _command(self, line: str) -> tuple[bytes, can.Message | None]:
        if not line:
            return OK, None
        cmd = line[0]
        if cmd in "tTrR":
            if not self.is_open or self.listen_only:
                return ERROR, None
            frame = parse_frame(line)
            if frame is None:
                return ERROR, None
            return (b"Z\r" if frame.is_extended_id else b"z\r"), frame
        if cmd in "OL":
            if self.is_open:
                return ERROR, None
            self.is_open, self.listen_only = True, cmd == "L"
            return OK, None
        if cmd == "C":
            self.is_open = False
            return OK, None
        if cmd in "Ss":
            return (ERROR, None) if self.is_open else (OK, None)
        if cmd == "Z" and line[1:] in ("0", "1"):
            self.timestamps = line[1:] == "1"
            return OK, None
        if cmd == "N":
            return b"N" + self.serial_number.encode() + OK, None
        if cmd in _REPLIES:
            return _REPLIES[cmd], None
        if cmd in _IGNORED:
            return OK, None
        return ERROR, None

    def deliver(self, frames: list[can.Message]) -> None:
        """Frames seen on the bus, to the host while the channel is open."""
        if self.is_open and frames:
            self.port.write(b"".join(frame_line(msg, self.timestamps) for msg in frames))

    def close(self) -> None:
        self.port.close()


__all__ = ["SlcanAdapter", "frame_line", "parse_frame"]
