"""Repro: two `rig run` of the same plan started at once with the same --out.
Expected: the second is refused (exit 2: the folder is in use by another run), or one run's
results only. Seen: both run, every target is written twice to one results.csv (16 rows for
8 targets), and both exit 1 with `spec fail` ("X targets scored 16, limit 8..8") although
every target passed."""
import subprocess
import sys
import tempfile
from pathlib import Path

root = Path(__file__).resolve().parents[2]
out = Path(tempfile.mkdtemp(prefix="two-runs-")) / "run"
cmd = [sys.executable, "-m", "rig.cli", "run", "random", "-o", "count=8", "--seed", "2", "--rerun", "off", "--out", str(out)]
a, b = (subprocess.Popen(cmd, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(2))
for p in (a, b):
    text = p.communicate(timeout=300)[0]
    print("exit", p.returncode, "|", text.strip().splitlines()[-1] if text.strip() else "")
print(len((out / "results.csv").read_text().splitlines()) - 1, "rows in", out / "results.csv")
