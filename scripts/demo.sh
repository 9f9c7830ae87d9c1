#!/usr/bin/env bash
# The main job: a simulated day flight through the whole payload. Tracks are published on
# loopback over zenoh (tcp/127.0.0.1:7447) and MAVLink (camera component 1/100 speaking to the
# GCS port udp 14550), a ground-station process (scripts/demo_ground.py) hears them, the
# MCAP log lands in logs/ (open it in Foxglove), and a one-screen summary is printed.
# Extra args go to `payload run`, e.g. `bash scripts/demo.sh --duration 3 --set sim.lighting=night`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup_env.sh
PY=.venv/bin/python
GROUND_OUT="$(mktemp)"
MARK="$(mktemp)"  # logs newer than this are the ones this run wrote
GROUND_PID=""
PAYLOAD_PID=""
SIGNAL=""

# Children end with the script, however it ends: a Ctrl-C reaches them from the terminal (a
# grace period lets the payload finalise its log before a second signal would hurry it), a
# SIGTERM/SIGHUP to this script alone or its own failure is passed on as SIGTERM; whatever
# still runs 15 s later is killed. The payload ran as a foreground child before: a SIGTERM
# to the script left it flying and holding port 7447 for the rest of the flight, and the
# next demo failed "address already in use".
alive() {
  local p
  for p in "$@"; do kill -0 "$p" 2>/dev/null && return 0; done
  return 1
}
stop_children() {
  local pids=() p
  for p in "$PAYLOAD_PID" "$GROUND_PID"; do [[ -n "$p" ]] && pids+=("$p"); done
  [[ ${#pids[@]} -eq 0 ]] && return 0
  if [[ "$SIGNAL" == INT ]]; then
    for _ in $(seq 30); do alive "${pids[@]}" || break; sleep 0.1; done
  fi
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for _ in $(seq 150); do alive "${pids[@]}" || break; sleep 0.1; done
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap 'stop_children; rm -f "$GROUND_OUT" "$MARK"' EXIT
trap 'SIGNAL=INT; exit 130' INT
trap 'exit 143' TERM
trap 'exit 129' HUP

# The ground only connects to 7447, so a process already listening there (another payload,
# a zenoh router) would feed it while this payload fails to listen: one line, exit 2.
"$PY" - <<'PY' || exit 2
import socket
import sys

s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a finished run in TIME_WAIT is free
try:
    s.bind(("127.0.0.1", 7447))
except OSError as exc:
    sys.exit(f"demo: tcp 127.0.0.1:7447, the payload's zenoh port, is in use ({exc.strerror}):"
             " stop the process listening there (`ss -ltnp 'sport = :7447'` names it)")
PY
# the ground side first (it owns the GCS port; zenoh connects once the payload listens)
"$PY" scripts/demo_ground.py --zenoh tcp/127.0.0.1:7447 --mavlink udpin:127.0.0.1:14550 \
    --duration 300 >"$GROUND_OUT" 2>&1 &
GROUND_PID=$!
for _ in $(seq 100); do
    grep -q READY "$GROUND_OUT" 2>/dev/null && break
    kill -0 "$GROUND_PID" 2>/dev/null || { cat "$GROUND_OUT" >&2; exit 2; }
    sleep 0.1
done
grep -q READY "$GROUND_OUT" || { echo "demo: ground station did not start" >&2; exit 2; }
# In the background so that the traps above run while it flies (bash runs a trap only once
# its foreground child has exited). A Ctrl-C in flight reaches the payload from the terminal
# too: it stops at the next slice and finalises its log, then the summary of the shortened
# flight follows, as when it was a foreground child.
.venv/bin/payload run --config configs/sim_day.toml "$@" &
PAYLOAD_PID=$!
trap 'SIGNAL=INT' INT
payload_rc=0
while :; do
    payload_rc=0
    wait "$PAYLOAD_PID" || payload_rc=$?
    # a trapped signal returns from wait (> 128) while the payload is still finishing
    (( payload_rc > 128 )) && kill -0 "$PAYLOAD_PID" 2>/dev/null || break
done
PAYLOAD_PID=""
trap 'SIGNAL=INT; exit 130' INT
[[ $payload_rc -eq 0 ]] || exit "$payload_rc"
kill -TERM "$GROUND_PID" 2>/dev/null || true
ground_rc=0
wait "$GROUND_PID" || ground_rc=$?
GROUND_PID=""
echo
sed '/^READY$/d' "$GROUND_OUT"
if [[ $ground_rc -ne 0 ]]; then
    echo "demo: the ground station failed (exit $ground_rc)" >&2
    exit 1
fi
# The log this run wrote, not the newest in logs/ (a run given --out or run.out_dir wrote
# elsewhere and the summary was a previous flight's); the oldest new one is the first part
# of a rotated log.
LOG=""
for f in logs/*.mcap; do
    if [[ -f "$f" && "$f" -nt "$MARK" ]] && [[ -z "$LOG" || "$f" -ot "$LOG" ]]; then
        LOG="$f"
    fi
done
if [[ -z "$LOG" ]]; then
    echo "demo: payload run wrote no log in $ROOT/logs (a log given by --out or run.out_dir" \
         "is not summarised)" >&2
    exit 1
fi
LOG="$ROOT/$LOG"  # the script may have been started from another directory
# Each step's output is taken whole, then cut to fit the screen: `cmd | head || true` (for
# head's SIGPIPE) let a failing step pass, and the export's `&& echo` hid its failure.
show() {  # show N CMD...: the first N lines CMD printed; CMD's failure is the demo's
  local n="$1" out rc=0
  shift
  out="$("$@")" || rc=$?
  sed -n "1,${n}p" <<<"$out"
  return "$rc"
}
echo
show 12 .venv/bin/payload info "$LOG"
echo
echo "score against the simulator's ground truth (payload score; docs/scoring.md):"
show 5 .venv/bin/payload score "$LOG"
KML="${LOG%.mcap}.kml"
.venv/bin/payload export "$LOG" "$KML" --force >/dev/null
echo "intruder tracks, alerts and the flight path for Google Earth / QGIS: $KML (payload export)"
echo "open $LOG in Foxglove (app.foxglove.dev or the desktop app: File > Open local file)"
