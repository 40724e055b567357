#!/bin/bash
dir=$1; n=$2; sig=$3; shift 3
"$@" > /tmp/h9e/ks.out 2>&1 &
pid=$!
for i in $(seq 1 600); do
  if [ -f "$dir/results.csv" ] && [ $(wc -l < "$dir/results.csv") -gt $n ]; then break; fi
  sleep 0.2
done
for c in $(pgrep -P $pid); do echo "child $c: $(tr '\0' ' ' < /proc/$c/cmdline | cut -c1-80)"; kill -$sig $c; break; done
wait $pid; echo "rc=$?"
tail -3 /tmp/h9e/ks.out
