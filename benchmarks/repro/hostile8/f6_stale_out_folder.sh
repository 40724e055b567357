#!/bin/bash
# rig run --out DIR where DIR holds a finished run of the same spec made by an older stagerig / stage model:
# "holds this same run: continuing it" and last week's verdict (exit 0), though this build fails (exit 1).
# Needs a checkout you may edit: CHECKOUT (its .venv/bin/rig is used).
CHECKOUT=${CHECKOUT:?give a scratch checkout with its own venv}
RIG=$CHECKOUT/.venv/bin/rig . "$(dirname "$0")/common.sh"
$RIG run random -o count=5 --rerun off --out OLD 2>&1 | tail -1
cp $CHECKOUT/plant_sim/model/params.py params.bak
sed -i 's/^PARAMS_VERSION = .*/PARAMS_VERSION = "2027.01-1"/; s/fine_tune_max_loops: int = 3/fine_tune_max_loops: int = 0/' $CHECKOUT/plant_sim/model/params.py
$RIG run random -o count=5 --rerun off --out OLD 2>&1 | tail -2; echo "same --out, new model: exit ${PIPESTATUS[0]}"
$RIG run random -o count=5 --rerun off --out NEW 2>&1 | tail -1; echo "fresh --out, new model: exit ${PIPESTATUS[0]}"
cp params.bak $CHECKOUT/plant_sim/model/params.py
