#!/bin/bash
# A campaign folder accepts a finished task's files that are not that unit's (another campaign's, or another
# unit's of the same campaign renamed): the yield goes 1/2 (fail, exit 1) -> 1/1 pass (exit 0).
. "$(dirname "$0")/common.sh"
printf 'seed = 1\nunits = 2\ncontrollers = ["smc"]\nrequired_yield = 1.0\n[plans.random]\ncount = 3\n[vary]\n"friction.Fc" = { dist = "tolerance", pct = 10 }\n' > c1.toml
$RIG campaign c1.toml --out C1 --workers 2 2>&1 | tail -2; echo "honest: exit ${PIPESTATUS[0]}"
cp -r C1 C1y; d=plan=random/controller=smc
for p in summary targets; do cp C1/$p/$d/unit-00001.parquet C1y/$p/$d/unit-00000.parquet; done
$RIG campaign c1.toml --out C1y --workers 2 2>&1 | tail -2; echo "unit 1's files as unit 0's: exit ${PIPESTATUS[0]}"
