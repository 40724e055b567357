"""Attacks that were correctly refused. Usage: python r_refused.py MODE, MODE one of
  early      forged done (plausible tick/position) while the move runs, lockstep
  clockans   forged SIM_CLOCK(event=1) answering the rig's grant at once + forged done
  after      forged different done right after the stage's real one
  dupdone    the stage's real MOVE_DONE pair sent again (a duplicating link)
  bigtick    forged SIM_CLOCK answer with a huge tick to the rig's grant, then a normal move"""
import sys

from drivers import protocol
from plant_sim.bench import sim_protocol
from common import Bench, CTRL_ID, MOVE_ID, PONG_ID, forged_done

mode = sys.argv[1]
DONE = protocol.message("MOVE_DONE").frame_id
TIME = protocol.message("MOVE_DONE_TIME").frame_id
b = Bench(lockstep=True)
st = {"tick": 0, "move": None, "done": [], "n": 0}


def on(msg):
    i = msg.arbitration_id
    if i == PONG_ID:
        st["tick"] = protocol.decode(msg)[1]["tick"]
    if i == MOVE_ID:
        f = protocol.decode(msg, scaling=True)[1]
        st["move"] = (int(f["axis"]), int(f["seq"]), f["target"])
    if i == CTRL_ID and st["move"]:
        f = sim_protocol.decode(msg)
        if f["stop_on_event"] and st["n"] == 0 and mode in ("early", "clockans"):
            st["n"] += 1
            ax, seq, tgt = st["move"]
            if mode == "clockans":
                b.send(sim_protocol.encode(sim_protocol.CLOCK, seq=f["seq"], lockstep=1, event=1, tick=st["tick"] + 3000))
            b.send(*forged_done(ax, seq, round(tgt / protocol.COUNT_M), st["tick"] + 2999, settle_ticks=1000))
        if mode == "bigtick" and st["n"] == 0:
            st["n"] += 1
            b.send(sim_protocol.encode(sim_protocol.CLOCK, seq=f["seq"], lockstep=1, event=1, tick=(1 << 40) - 5))
    if i in (DONE, TIME) and mode in ("after", "dupdone"):
        st["done"].append(msg)
        if len(st["done"]) == 2 and st["n"] == 0:
            st["n"] += 1
            if mode == "dupdone":
                b.send(*st["done"])
            else:
                f = protocol.decode(st["done"][0])[1]
                t = protocol.decode(st["done"][1])[1]
                b.send(*forged_done(f["axis"], f["seq"], f["position"] + 500, t["tick"], settle_ticks=t["settle_ticks"]))


b.listen(on)
c = b.client
try:
    c.ping()
    d = c.move_and_wait("X", 5e-3)
    c.check_move("X")
    truth = b.sim.call(lambda s: s.encoder_counts("X"))
    print("returned", d, "| simulator encoder", truth, "| OK" if truth == d.position_counts else "| WRONG")
    d2 = c.move_and_wait("X", 6e-3)
    c.check_move("X")
    print("second move", d2, "| simulator encoder", b.sim.call(lambda s: s.encoder_counts("X")))
except Exception as err:
    print("RAISED", type(err).__name__, err)
finally:
    b.close()
