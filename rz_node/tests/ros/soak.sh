#!/usr/bin/env bash
# Soak benchmark (BENCHMARKS.md, "Soak"): rz_agent fed open-loop by rz_bench_node at RATE Hz for
# DURATION seconds over loopback; per window (WINDOW s): observations sent, answered, lost,
# fallback answers, round-trip p50/p99/max, and the agent's RSS (VmRSS from /proc); at the end
# the agent's own summary (deadline misses, lost observations by sequence gap, rejected).
#   bash rz_node/tests/ros/soak.sh [DURATION_S] [RATE_HZ] [SIMS] [DEADLINE_MS] [WINDOW_S]
# Defaults: 1800 s at 1000 Hz, 16 simulations, deadline 1 ms, 60 s windows, the committed
# CartPole checkpoint. Writes ${RZ_SOAK_JSON:-results/bench/soak.json} and prints a table.
# RZ_BIN=<dir with the binaries> skips the set-up and the build.
set -euo pipefail
cd "$(dirname "$0")/../../.."
source launch_scripts/lib.sh
DURATION="${1:-1800}"; RATE="${2:-1000}"; SIMS="${3:-16}"; DEADLINE="${4:-1.0}"; WINDOW="${5:-60}"
OUT_JSON="${RZ_SOAK_JSON:-results/bench/soak.json}"
[ -n "${RZ_BIN:-}" ] || rz_setup
source sim_bridge/env.sh
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 150 + $$ % 80 ))}" ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
RZ_LOG="$(mktemp -d "${TMPDIR:-/tmp}/rz-soak.XXXXXX")"
trap 'rz_stop_all 3' EXIT
CKPT=assets/cartpole_smuzero
NS=/soak_$$
rz_start agent timeout $(( DURATION + 120 )) "$RZ_BIN/rz_agent" --checkpoint "$CKPT" --num-simulations "$SIMS" \
  --deadline-ms "$DEADLINE" --ros-args -r "__ns:=$NS" -p search_info_topic:=
pid="$(rz_pid agent)"
sleep 1
apid="$(pgrep -P "$pid" -x rz_agent || echo "$pid")"  # rz_agent under timeout
rss() { awk '/VmRSS/ {print $2}' "/proc/$1/status" 2>/dev/null || echo 0; }
( t0=$(date +%s); while kill -0 "$pid" 2>/dev/null; do
    echo "{\"t_s\": $(( $(date +%s) - t0 )), \"rss_kib\": $(rss "$apid"), \"load1\": $(cut -d' ' -f1 /proc/loadavg)}"; sleep "$WINDOW"; done ) > "$RZ_LOG/rss.jsonl" &
timeout $(( DURATION + 90 )) "$RZ_BIN/rz_bench_node" --obs-dim 4 --rate-hz "$RATE" --duration-s "$DURATION" \
  --window-s "$WINDOW" --ns "$NS" > "$RZ_LOG/windows.jsonl" 2> "$RZ_LOG/bench.err"
rz_stop agent 5
mkdir -p "$(dirname "$OUT_JSON")"
"$RZ_PYTHON" - "$RZ_LOG" "$OUT_JSON" "$DURATION" "$RATE" "$SIMS" "$DEADLINE" "$WINDOW" "$CKPT" <<'PYEOF'
import json, os, sys
log, out, duration, rate, sims, deadline, window, ckpt = sys.argv[1:]
lines = [json.loads(l) for l in open(os.path.join(log, "windows.jsonl")) if l.startswith("{")]
windows = [l for l in lines if l.get("rz_bench_node") == "window"]
total = next(l for l in lines if l.get("rz_bench_node") == "summary")
rss = [json.loads(l) for l in open(os.path.join(log, "rss.jsonl")) if l.strip()]
agent = [json.loads(l) for l in open(os.path.join(log, "agent.out")) if '"rz_agent"' in l][-1]
for w in windows:  # the RSS sample taken nearest the window's end
    near = min(rss, key=lambda r: abs(r["t_s"] - w["t_s"])) if rss else {}
    w["rss_kib"], w["load1"] = near.get("rss_kib"), near.get("load1")
def slope(xs, ys):
    n = len(xs)
    if n < 2:
        return 0.0
    mx, my = sum(xs) / n, sum(ys) / n
    den = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / den if den else 0.0
half = windows[len(windows) // 2:]
trend = {
    "rss_kib_per_min_second_half": slope([w["t_s"] / 60 for w in half], [w["rss_kib"] or 0 for w in half]),
    "rtt_p99_ms_per_min_second_half": slope([w["t_s"] / 60 for w in half], [w["rtt_p99_ms"] for w in half]),
}
res = {"command": f"bash rz_node/tests/ros/soak.sh {duration} {rate} {sims} {deadline} {window}",
       "checkpoint": ckpt, "rate_hz": float(rate), "simulations": int(sims), "deadline_ms": float(deadline),
       "windows": windows, "total": total, "trend": trend,
       "agent": {k: agent.get(k) for k in ("observations", "actions", "search_actions", "fallback_actions",
                 "deadline_misses", "worker_busy", "lost_observations", "rejected", "latency_p50_ms",
                 "latency_p99_ms", "latency_max_ms", "search_p50_ms")}}
json.dump(res, open(out, "w"), indent=1)
print(f"{'window':>6} {'t_s':>7} {'sent':>7} {'answered':>8} {'lost':>6} {'fallback':>8} {'p50 ms':>7} {'p99 ms':>7} {'RSS MiB':>8} {'load':>5}")
for w in windows:
    print(f"{w['window']:>6} {w['t_s']:>7.0f} {w['sent']:>7} {w['answered']:>8} {w['lost']:>6} {w['fallbacks']:>8} "
          f"{w['rtt_p50_ms']:>7.3f} {w['rtt_p99_ms']:>7.3f} {(w['rss_kib'] or 0) / 1024:>8.1f} {w['load1'] or 0:>5}")
print("trend", trend)
print("agent", res["agent"])
PYEOF
trap - EXIT
