"""F2: one lost frame (the stage's MOVE_DONE_TIME of a move) plus a second node that, seeing a MOVE_DONE
with no MOVE_DONE_TIME after it, sends its own MOVE_DONE_TIME: the router pairs the stage's real
MOVE_DONE with the forged time half, and wait_done returns a done with the forger's settle_ticks and
tick, no error. Usage: python f2_lost_time_half_forged.py [lockstep|free] [settle_ticks] [tick_shift]"""
import sys
import threading

from drivers import protocol
from plant_sim.bench import sim_protocol
from common import Bench, CLOCK_ID, DropOnce, frame

mode = sys.argv[1] if len(sys.argv) > 1 else "lockstep"
FORGED_SETTLE = int(sys.argv[2]) if len(sys.argv) > 2 else 7
SHIFT = int(sys.argv[3]) if len(sys.argv) > 3 else 0
TIME_ID = protocol.message("MOVE_DONE_TIME").frame_id
DONE_ID = protocol.message("MOVE_DONE").frame_id
STAGE_IDS = {protocol.message(n).frame_id for n in ("ACK", "PONG", "MOVE_DONE", "MOVE_DONE_TIME", "STATUS",
                                                     "STATUS_CLOCK", "FAULT", "PUSHED")}
link = {}


def wrap(t):
    link["t"] = DropOnce(t, lambda f: f.arbitration_id == TIME_ID)
    return link["t"]


b = Bench(lockstep=(mode == "lockstep"), wrap=wrap)
state = {"pending": None, "gen": 0, "clock": None}


def on(msg):
    if msg.arbitration_id == CLOCK_ID:
        state["clock"] = sim_protocol.decode(msg)["tick"]
        return
    if msg.arbitration_id not in STAGE_IDS:
        return
    state["gen"] += 1
    if msg.arbitration_id == DONE_ID:
        f = protocol.decode(msg)[1]
        gen = state["gen"]

        def later():  # no time half within 3 ms, and nothing else from the stage since: it was lost
            if state["gen"] == gen:
                # the forger's guess at the tick: the clock's answer (lockstep: one past the done), else the last PONG
                tick = (state["clock"] - 1 if mode == "lockstep" and state["clock"] else state["pong"] + 3000) + SHIFT
                b.send(frame("MOVE_DONE_TIME", seq_low=f["seq"] & 0xFF, settle_ticks=FORGED_SETTLE,
                             tick=tick & protocol.CLOCK_MASK))
        threading.Timer(0.003, later).start()
    if msg.arbitration_id == protocol.message("PONG").frame_id:
        state["pong"] = protocol.decode(msg)[1]["tick"]


b.listen(on)
c = b.client
try:
    c.set_controller("X", "smc-ft")
    c.ping()
    done = c.move_and_wait("X", 5e-3)
    c.check_move("X")
    real = protocol.decode(link["t"].dropped[0])[1] if link["t"].dropped else None
    print("wait_done returned:", done)
    print("check_move passed")
    print("the stage's own (lost) MOVE_DONE_TIME:", real)
    if real and (real["settle_ticks"], real["tick"]) != (done.settle_ticks, done.tick & protocol.CLOCK_MASK):
        print(f"RESULT: WRONG DONE ACCEPTED SILENTLY: settle {done.settle_time_s * 1e3:.1f} ms reported, "
              f"{real['settle_ticks'] * protocol.TICK_S * 1e3:.1f} ms real; tick {done.tick} vs {real['tick']}")
except Exception as err:
    print("RAISED", type(err).__name__, err)
finally:
    b.close()
