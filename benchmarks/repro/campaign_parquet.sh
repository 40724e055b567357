#!/bin/sh
# Repro: a campaign folder whose Parquet files were damaged, continued with the same command.
# Expected: exit 2, one line naming the file that cannot be read (or the task run again and the
# file replaced). Seen:
#   summary/.../unit-00000.parquet overwritten with 100 random bytes -> exit 1 (= "a controller
#       missed its yield") with a traceback ending "this is not a parquet file."
#   targets/.../unit-00001.parquet cut in half -> exit 0 "campaign: pass", the file left as it
#       was: pd.read_parquet("DIR/targets") (docs/campaign.md) then fails.
#   targets/.../unit-00000.parquet deleted -> exit 0 "campaign: pass", that unit's targets gone
#       without a word (the task is not run again).
set -u
cd "$(dirname "$0")/../.."
out=$(mktemp -d)
printf 'seed = 7\nunits = 2\ncontrollers = ["smc-ft"]\nretries = 0\n[plans.random]\ncount = 5\n[vary]\n"friction.Fc" = { dist = "normal", mean = 1.34, std = 0.10 }\n' > "$out/spec.toml"
.venv/bin/rig campaign "$out/spec.toml" --workers 1 --out "$out/base" > /dev/null 2>&1
for k in corrupt cut deleted; do cp -r "$out/base" "$out/$k"; done
head -c 100 /dev/urandom > "$(ls "$out"/corrupt/summary/*/*/unit-00000.parquet)"
f=$(ls "$out"/cut/targets/*/*/unit-00001.parquet); head -c $(($(stat -c %s "$f") / 2)) "$f" > "$f.x" && mv "$f.x" "$f"
rm "$(ls "$out"/deleted/targets/*/*/unit-00000.parquet)"
for k in corrupt cut deleted; do
    .venv/bin/rig campaign "$out/spec.toml" --workers 1 --out "$out/$k" > "$out/$k.log" 2>&1
    echo "$k: exit $? | traceback: $(grep -c 'Traceback' "$out/$k.log") | $(tail -1 "$out/$k.log")"
done
.venv/bin/python -c "import pandas as pd,sys; pd.read_parquet(sys.argv[1])" "$out/cut/targets" 2>&1 | tail -1
