# Hostile review round 8: one script per finding (each says what was seen and what is expected).
# source me: RIG (default: this checkout's .venv/bin/rig), W (a scratch folder)
RIG=${RIG:-$(cd "$(dirname "${BASH_SOURCE[0]}")/../../.." && pwd)/.venv/bin/rig}
W=${W:-$(mktemp -d /tmp/h8ev.XXXX)}
cd "$W" || exit 1
echo "working in $W with $RIG"
# wait until results.csv of $1 holds $3 rows of controller $2, then SIGINT the rig writing it
interrupt_after() {
  for i in $(seq 1 240); do n=$(grep -c ",$2," "$1/results.csv" 2>/dev/null); [ "${n:-0}" -ge "$3" ] && break; sleep 0.25; done
  sleep 0.2; pid=$(pgrep -f -- "bin/rig run .*--out $1 " | head -1); echo "SIGTERM to rig pid $pid after $n rows of $2"
  kill -TERM "$pid"; while kill -0 "$pid" 2>/dev/null; do sleep 0.2; done
}
