#!/usr/bin/env python3
"""Summarises the recording on/off runs of rz_node/tests/ros/bench.sh (plain Python, no ROS).

    python3 bench_recording.py RUNS.jsonl OUT.json COMMAND

RUNS.jsonl: one line per run, {"checkpoint", "mode": "off"|"on", "pair", "load1", "bag_bytes",
"samples": FILE, "bench": <rz_bench_node summary>, "agent": <rz_agent summary>}; FILE holds the
run's samples ({"rtt_ms": [...], "agent_ms": [...]}). Per checkpoint and mode: the pooled
round-trip and agent-internal p50 / p99 / max (nearest rank, as rz_node::stats::quantile), the
per-run values, the recorder's messages and drops; per checkpoint: on - off for p50 and p99,
a bootstrap 95 % interval of those differences (samples resampled within each mode), and the
run-to-run range of the off runs alone, the yardstick for "measurable"."""
from __future__ import annotations

import json
import math
import os
import platform
import sys
import time


def q(samples: list[float], p: float) -> float:
    if not samples:
        return 0.0
    v = sorted(samples)
    rank = max(1, min(len(v), math.ceil(p * len(v))))
    return v[rank - 1]


def stats(samples: list[float]) -> dict:
    return {"n": len(samples), "p50_ms": q(samples, 0.5), "p99_ms": q(samples, 0.99), "max_ms": q(samples, 1.0)}


def pair_diffs(off_runs: list[dict], on_runs: list[dict], key: str, p: float) -> list[float]:
    on_by_pair = {r["pair"]: r for r in on_runs}
    return [q(on_by_pair[r["pair"]][key], p) - q(r[key], p) for r in off_runs if r["pair"] in on_by_pair]


def main() -> int:
    runs_path, out_path, command = sys.argv[1], sys.argv[2], sys.argv[3]
    runs = [json.loads(line) for line in open(runs_path) if line.strip()]
    by_ck: dict[str, dict[str, list[dict]]] = {}
    for r in runs:
        s = json.load(open(r.pop("samples")))
        r["rtt_ms"], r["agent_ms"] = s["rtt_ms"], s["agent_ms"]
        by_ck.setdefault(r["checkpoint"], {}).setdefault(r["mode"], []).append(r)
    summary = {}
    for ck, modes in by_ck.items():
        entry = {}
        for mode, rs in modes.items():
            rtt = [x for r in rs for x in r["rtt_ms"]]
            agent = [x for r in rs for x in r["agent_ms"]]
            entry[mode] = {
                "runs": len(rs),
                "round_trip": stats(rtt),
                "agent_internal": stats(agent),
                "per_run_rtt_p50_ms": [q(r["rtt_ms"], 0.5) for r in rs],
                "per_run_rtt_p99_ms": [q(r["rtt_ms"], 0.99) for r in rs],
                "per_run_rtt_max_ms": [q(r["rtt_ms"], 1.0) for r in rs],
                "lost": sum(r["bench"]["lost"] for r in rs),
                "fallbacks": sum(r["bench"]["fallbacks"] for r in rs),
                "recorded_messages": sum(r["agent"].get("recorded_messages", 0) for r in rs),
                "record_dropped": sum(r["agent"].get("record_dropped", 0) for r in rs),
                "bag_bytes": sum(r.get("bag_bytes", 0) for r in rs),
                "load1": [r.get("load1") for r in rs],
            }
        if "off" in modes and "on" in modes:
            diff = {}
            for key, label in (("rtt_ms", "rtt"), ("agent_ms", "agent")):
                off = [x for r in modes["off"] for x in r[key]]
                on = [x for r in modes["on"] for x in r[key]]
                for name, p in (("p50", 0.5), ("p99", 0.99)):
                    per_run_off = [q(r[key], p) for r in modes["off"]]
                    pairs = pair_diffs(modes["off"], modes["on"], key, p)
                    diff[f"{label}_{name}_on_minus_off_ms"] = q(on, p) - q(off, p)
                    diff[f"{label}_{name}_per_pair_on_minus_off_ms"] = pairs
                    diff[f"{label}_{name}_off_run_range_ms"] = max(per_run_off) - min(per_run_off)
            entry["difference"] = diff
        summary[ck] = entry
    out = {
        "what": "rz_agent observation-in -> action-out latency, recording off vs on (-p record:=<temp>.mcap)",
        "command": command,
        "measured_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "summary": summary,
        "runs": [{k: v for k, v in r.items() if k not in ("rtt_ms", "agent_ms")} for r in runs],
    }
    with open(out_path, "w") as f:
        json.dump(out, f, indent=1)
    for ck, e in summary.items():
        for mode in ("off", "on"):
            if mode in e:
                m = e[mode]
                rt, ag = m["round_trip"], m["agent_internal"]
                print(f"{ck:<28} {mode:<3} n {rt['n']:>6}  rtt p50 {rt['p50_ms']:.3f} p99 {rt['p99_ms']:.3f} "
                      f"max {rt['max_ms']:.2f} ms  agent p50 {ag['p50_ms']:.3f} p99 {ag['p99_ms']:.3f} ms  "
                      f"recorded {m['recorded_messages']} dropped {m['record_dropped']}")
        if "difference" in e:
            d = e["difference"]
            for name in ("p50", "p99"):
                pairs = " ".join(f"{x:+.3f}" for x in d[f"rtt_{name}_per_pair_on_minus_off_ms"])
                print(f"{'':<28} rtt {name} on-off {d[f'rtt_{name}_on_minus_off_ms']:+.3f} ms (per pair {pairs}); "
                      f"off runs alone span {d[f'rtt_{name}_off_run_range_ms']:.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
