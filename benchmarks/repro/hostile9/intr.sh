#!/bin/bash
# usage: intr.sh DIR NROWS SIG cmd...   (runs cmd in bg, waits for DIR/results.csv to have >NROWS lines, sends SIG to the rig)
dir=$1; n=$2; sig=$3; shift 3
python3 -c "import signal,os,sys; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execvp(sys.argv[1], sys.argv[1:])" "$@" > /tmp/h9e/last.out 2>&1 &
pid=$!
for i in $(seq 1 600); do
  if [ -f "$dir/results.csv" ] && [ $(wc -l < "$dir/results.csv") -gt $n ]; then break; fi
  sleep 0.2
done
kill -$sig $pid
wait $pid; echo "rc=$?"
tail -3 /tmp/h9e/last.out
