"""Benchmark: the realtime loop. The lab mission through `sling run --mode realtime`
at 100 Hz and 1 kHz, with and without the recorder, idle and with one core
loaded by a bounded busy-loop process, the loop's nodes under SCHED_FIFO
(`--realtime-priority 50`, the default) and under the default scheduler
(`--realtime-priority 0`): state->command latency (p50/p99/max, as
the supervisor sees it), deadline misses (a state answered later than one
control period, or never), the simulator's pacing jitter, peak tension against
the offline run at the same period, and the outcome `sling run` reports.

    .venv/bin/python bench/realtime_loop.py [--priority 50 0] [--repeat 1] [--json]

Targets (issue 9): at 100 Hz with the recorder, idle: latency p99 <= 2 ms and
peak tension within 1 % of offline; at 1 kHz idle: the mission completes within
2 % of the offline peak tension with <= 1 % deadline misses; under load every
miss counted and the outcome honest (degraded or tripped when they are many).
"""
from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SLING = str(Path(sys.executable).parent / "sling")
CONFIG = ROOT / "config" / "lab_tabletop.yaml"
PERIODS = (0.01, 0.001)  # s: 100 Hz and 1 kHz
BUSY_LOOP = "import time\nend = time.monotonic() + 150\nwhile time.monotonic() < end: pass"


def offline_peak(period: float) -> float:
    from sling_ros.core.config import load_mission
    from sling_ros.core.simulate import simulate
    return simulate(load_mission(CONFIG, {"control_period": period})).summary["peak_tension_N"]


def run(period: float, record: bool, loaded: bool, priority: int) -> dict:
    """One realtime run; with `loaded`, a busy loop on one core for its duration."""
    load = subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) if loaded else None
    try:
        with tempfile.TemporaryDirectory(prefix="sling-bench-") as tmp:
            args = [SLING, "run", "--config", str(CONFIG), "--mode", "realtime", "--json",
                    "--set", f"control_period={period}", "--timeout", "100",
                    "--realtime-priority", str(priority),
                    *(["--runs-dir", tmp] if record else ["--no-record"])]
            out = subprocess.run(args, capture_output=True, text=True, timeout=150)
    finally:
        if load is not None:
            load.kill()
            load.wait()
    result = json.loads(out.stdout)
    result["exit_code"] = out.returncode
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--priority", nargs="+", type=int, default=[50, 0],
                        help="--realtime-priority of the runs (0: the default scheduler)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per configuration")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    peaks = {period: offline_peak(period) for period in PERIODS}
    for period, record, loaded, priority, _ in itertools.product(
            PERIODS, (False, True), (False, True), args.priority, range(args.repeat)):
        r = run(period, record, loaded, priority)
        t, p = r.get("timing", {}), r.get("pacing", {})
        rows.append({
            "rate_hz": round(1 / period), "recorder": record, "load": loaded,
            "scheduler": f"FIFO {priority}" if priority else "default",
            "outcome": r.get("outcome"), "exit": r["exit_code"],
            "p50_ms": t.get("latency_p50_ms"), "p99_ms": t.get("latency_p99_ms"),
            "max_ms": t.get("latency_max_ms"), "states": t.get("states"),
            "misses": t.get("deadline_misses"),
            "miss_pct": 100 * (t.get("deadline_miss_fraction") or 0.0),
            "jitter_p99_ms": p.get("pacing_jitter_p99_ms"),
            "jitter_max_ms": p.get("pacing_jitter_max_ms"),
            "peak_vs_offline_pct": 100 * (r.get("peak_tension_N", float("nan"))
                                          / peaks[period] - 1),
            "violations": r.get("violations", []), "error": r.get("error")})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print("| rate | recorder | load | scheduler | outcome (exit) | p50 ms | p99 ms | max ms | misses "
          "| jitter p99/max ms | peak tension vs offline |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        def f(x, fmt=".2f"):
            return "—" if x is None else format(x, fmt)
        print(f"| {r['rate_hz']} Hz | {'on' if r['recorder'] else 'off'} | "
              f"{'1 core busy' if r['load'] else 'idle'} | {r['scheduler']} | "
              f"{r['outcome']} ({r['exit']}) | "
              f"{f(r['p50_ms'])} | {f(r['p99_ms'])} | {f(r['max_ms'])} | "
              f"{r['misses']}/{r['states']} ({r['miss_pct']:.2f} %) | "
              f"{f(r['jitter_p99_ms'])}/{f(r['jitter_max_ms'])} | "
              f"{r['peak_vs_offline_pct']:+.3f} % |")
    for r in rows:
        if r["violations"] or r["error"]:
            print(f"  {r['rate_hz']} Hz, recorder {'on' if r['recorder'] else 'off'}, "
                  f"{'loaded' if r['load'] else 'idle'}, {r['scheduler']}: "
                  f"{'; '.join(r['violations'])}"
                  f"{'; error: ' + r['error'] if r['error'] else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
