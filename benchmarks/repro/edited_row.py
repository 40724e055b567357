"""Repro: `rig report` of a run folder whose results.csv row was hand-edited (error_um set to
50 while its target_mm and reference_mm still say -0.06 um).
Expected: exit 2, "results.csv row N: error_um disagrees with reference_mm - target_mm" (a file
that cannot be trusted). Seen: exit 1, the report scores the edited value as a failed target."""
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

root = Path(__file__).resolve().parents[2]
out = Path(tempfile.mkdtemp(prefix="edited-")) / "run"
rig = [sys.executable, "-m", "rig.cli"]
subprocess.run([*rig, "run", "random", "-o", "count=8", "--seed", "2", "--rerun", "off", "--out", str(out)], cwd=root,
               capture_output=True, check=False)
df = pd.read_csv(out / "results.csv")
df.loc[0, "error_um"] = 50.0
df.to_csv(out / "results.csv", index=False)
done = subprocess.run([*rig, "report", str(out)], cwd=root, capture_output=True, text=True, check=False)
print("exit", done.returncode, "|", (done.stdout + done.stderr).strip().splitlines()[-1])
