"""F1: a second node forges a MOVE_DONE for the rig's running move, then sends its own
SIM_CONTROL with reset=1 and a grant past the rig's clock. The move vanishes with the reset (so the
simulator never sends a done of its own), STATUS says IDLE at a later tick, and wait_done returns the
forged done; check_move passes too. Usage: python f1_reset_forged_done.py [lockstep|free]"""
import sys
import threading

from drivers import protocol
from plant_sim.bench import sim_protocol
from common import Bench, CLOCK_ID, CTRL_ID, MOVE_ID, PONG_ID, control, forged_done

mode = sys.argv[1] if len(sys.argv) > 1 else "lockstep"
b = Bench(lockstep=(mode == "lockstep"))
state = {"tick": 0, "move": None, "fired": False}
fired = threading.Event()
answered = threading.Event()


def fire():
    axis, seq, target = state["move"]
    t = state["tick"]
    if mode == "lockstep":
        b.send(*forged_done(axis, seq, round(target / protocol.COUNT_M), t + 3000, settle_ticks=1000))
        b.send(control(seq=0xBEEF, lockstep=1, reset=1, until=t + 200_000))
    else:  # free running: reset, run past the rig's clock, release, and only then the forged done
        b.send(control(seq=0xBEEF, lockstep=1, reset=1, until=t + 5000))
        answered.wait(2)
        b.send(control(seq=0xBEF0, lockstep=0))  # free running again, as the rig had it
        b.send(*forged_done(axis, seq, round(target / protocol.COUNT_M), t + 3000, settle_ticks=1000))
    fired.set()


def on(msg):
    if msg.arbitration_id == PONG_ID:
        state["tick"] = max(state["tick"], protocol.decode(msg)[1]["tick"])
    elif msg.arbitration_id == CLOCK_ID:
        f = sim_protocol.decode(msg)
        state["tick"] = max(state["tick"], f["tick"])
        if f["seq"] == 0xBEEF and not f["running"]:
            answered.set()
    elif msg.arbitration_id == MOVE_ID and state["move"] is None:
        f = protocol.decode(msg, scaling=True)[1]
        state["move"] = (int(f["axis"]), int(f["seq"]), f["target"])
        if mode != "lockstep":
            threading.Thread(target=fire).start()
    elif msg.arbitration_id == CTRL_ID and mode == "lockstep" and state["move"] and not state["fired"]:
        f = sim_protocol.decode(msg)
        if f["stop_on_event"] and f["seq"] != 0xBEEF:
            state["fired"] = True
            threading.Thread(target=fire).start()


b.listen(on)
c = b.client
try:
    c.set_controller("X", "smc-ft")
    c.set_profile("X", 0.5, 1e-3)  # a long move: 20 mm at 1 mm/s
    c.ping()
    seq = c.move("X", 20e-3)
    done = c.wait_done("X")
    print("wait_done returned:", done)
    c.check_move("X")
    print("check_move passed")
    truth = b.sim.call(lambda s: (s.tick, s.encoder_counts("X"), s.state("X")))
    print(f"simulator truth: tick {truth[0]}, X encoder {truth[1]} counts (done said {done.position_counts}), "
          f"state {truth[2]!r}")
    st = c.status("X")
    print("rig's STATUS now:", st)
    print("RESULT: WRONG DONE ACCEPTED SILENTLY" if truth[1] != done.position_counts else "RESULT: done matched")
except Exception as err:
    print("RAISED", type(err).__name__, err)
finally:
    b.close()
