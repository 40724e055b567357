#!/bin/bash
# A normal clipped below only is not checked upwards: units draw inf / 1e308; the campaign ends
# "stopped: TaskFailed ... NaN to integer", exit 3 (machine trouble) instead of a spec error (exit 2).
. "$(dirname "$0")/common.sh"
printf 'seed = 1\nunits = 4\ncontrollers = ["smc-ft"]\nrequired_yield = 0.5\n[plans.random]\ncount = 3\n[vary]\n"friction.Fc" = { dist = "normal", mean = 1.34, std = 1e308, low = 0.9 }\n' > cinf.toml
$RIG campaign cinf.toml --out Cinf --workers 2 2>&1 | tail -1; echo "exit ${PIPESTATUS[0]}"
