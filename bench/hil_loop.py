"""Benchmark: the HIL loop. The lab mission through `sling run --mode hil` on each
emulated rig (CiA-402, ODrive, ros2_control) at 100 Hz, idle and with one or
both cores loaded by bounded busy-loop processes, the loop's nodes and the
emulator under SCHED_FIFO (`--realtime-priority 50`, the default) and under the
default scheduler (`--realtime-priority 0`): cycle (SYNC, or the cycle's start) ->
command-out latency (p50/p99/max, the drive node's own measure), cycle jitter
(how late each cycle started), cycles with missing feedback, the supervisor's
state->command latency and deadline misses, the longest gap of the driver's
keep-alive (CiA-402: its heartbeat; ODrive: the setpoints that feed the
watchdog; ros2_control: the joint states), CPU seconds per process, the outcome,
and how close the run comes to the offline one (peak tension, final kinetic
energy and hub rate at the mission's end).

    .venv/bin/python bench/hil_loop.py [--config lab_tabletop lab_ideal] [--backend cia402 ...]
        [--busy 0 1 2] [--priority 50 0] [--repeat 1] [--json]

The rig's mission (lab_tabletop: docked, torque-limited) by default; lab_ideal beside
it compares the loop on the ideal-actuator mission the process tests run.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SLING = str(Path(sys.executable).parent / "sling")
MISSIONS = ("lab_tabletop", "lab_ideal")
RIGS = {backend: ROOT / "config" / "drives" / f"{backend}_emulated.yaml"
        for backend in ("cia402", "odrive", "ros2_control")}
BUSY_LOOP = "import time\nend = time.monotonic() + 120\nwhile time.monotonic() < end: pass"
TICK = os.sysconf("SC_CLK_TCK")


def descendants(pid: int) -> dict[int, str]:
    """PID -> short name of every process under `pid`."""
    children: dict[int, list[int]] = {}
    names = {}
    for entry in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry))
        words = [w.decode() for w in cmdline if w]
        names[int(entry)] = next((Path(w).name for w in words if w.startswith(("sling", "/"))
                                  and "sling" in w and not w.endswith("python")), "?")
        if "emulate" in words:
            names[int(entry)] = "sling emulate"
    out, todo = {}, list(children.get(pid, []))
    while todo:
        p = todo.pop()
        out[p] = names.get(p, "?")
        todo += children.get(p, [])
    return out


def cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK  # utime + stime


def config(mission: str) -> Path:
    return ROOT / "config" / f"{mission}.yaml"


def run(mission: str, backend: str, busy: int, priority: int) -> dict:
    loads = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(busy)]
    cpu: dict[str, float] = {}
    try:
        with tempfile.TemporaryDirectory(prefix="sling-bench-") as tmp:
            proc = subprocess.Popen(
                [SLING, "run", "--config", str(config(mission)), "--mode", "hil", "--rig", str(RIGS[backend]),
                 "--json", "--timeout", "100", "--runs-dir", tmp,
                 "--realtime-priority", str(priority)],
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            seen: dict[int, tuple[str, float]] = {}
            while proc.poll() is None:  # the last CPU reading of each process before it ends
                for pid, name in descendants(proc.pid).items():
                    value = cpu_seconds(pid)
                    if value is not None:  # a name once known is kept (an exiting one has none)
                        known = seen.get(pid, ("?",))[0]
                        seen[pid] = (name if known == "?" else known, value)
                time.sleep(0.2)
            out = proc.stdout.read()
            for name, value in seen.values():
                cpu[name] = cpu.get(name, 0.0) + value
    finally:
        for load in loads:
            load.kill()
            load.wait()
    result = json.loads(out)
    result["exit_code"], result["cpu_s"] = proc.returncode, cpu
    return result


def offline_summary(mission: str) -> dict:
    sys.path.insert(0, str(ROOT))
    from sling_ros.core.config import load_mission
    from sling_ros.core.simulate import simulate
    return simulate(load_mission(config(mission))).summary


def row(mission: str, backend: str, busy: int, priority: int, r: dict, offline: dict) -> dict:
    d, t = r.get("drives", {}), r.get("timing", {})

    def vs_offline(key: str) -> str:
        return f"{100 * (r[key] / offline[key] - 1):+.1f} %" if r.get(key) else "-"
    return {
        "mission": mission, "backend": backend, "busy_cores": busy,
        "scheduler": f"FIFO {priority}" if priority else "default", "outcome": r.get("outcome"),
        "peak_tension": vs_offline("peak_tension_N"),
        "final_energy": vs_offline("final_kinetic_energy_J"),
        "final_rate": vs_offline("final_hub_rate_rad_s"),
        "cycle_cmd_p50_ms": d.get("sync_to_command_p50_ms"),
        "cycle_cmd_p99_ms": d.get("sync_to_command_p99_ms"),
        "cycle_cmd_max_ms": d.get("sync_to_command_max_ms"),
        "jitter_p99_ms": d.get("cycle_jitter_p99_ms"), "jitter_max_ms": d.get("cycle_jitter_max_ms"),
        "missed_cycles": f"{d.get('missed_cycles')}/{d.get('cycles')}",
        "state_cmd_p99_ms": round(t.get("latency_p99_ms", float("nan")), 3),
        "deadline_misses": t.get("deadline_misses"),
        "keepalive_gap_max_ms": d.get("heartbeat_gap_max_ms"),
        "cpu_s": {k: round(v, 2) for k, v in sorted(r["cpu_s"].items())},
        "why": next((e["event"] for e in r.get("events", []) if e["event"].startswith("trip")),
                    r.get("error", "")),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", nargs="+", choices=MISSIONS, default=[MISSIONS[0]])
    parser.add_argument("--backend", nargs="+", choices=list(RIGS), default=list(RIGS))
    parser.add_argument("--busy", nargs="+", type=int, choices=(0, 1, 2), default=[0, 1, 2],
                        help="cores loaded by busy loops")
    parser.add_argument("--priority", nargs="+", type=int, default=[50, 0],
                        help="--realtime-priority of the runs (0: the default scheduler)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per configuration")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    offline = {mission: offline_summary(mission) for mission in args.config}
    rows = [row(mission, backend, busy, priority, run(mission, backend, busy, priority),
                offline[mission])
            for backend in args.backend for busy in args.busy for priority in args.priority
            for _ in range(args.repeat) for mission in args.config]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    keys = [k for k in rows[0] if k not in ("cpu_s", "why")]
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")
    for r in rows:
        if r["why"]:
            print(f"  {r['mission']}, {r['backend']}, {r['busy_cores']} busy, {r['scheduler']}: "
                  f"{r['why']}")
    print("\nCPU seconds per process over a run (start-up, the 12 s mission, the hold check):")
    for r in rows:
        print(f"  {r['mission']:<12} {r['backend']:<12} {r['busy_cores']} busy  {r['scheduler']:<8} " + ", ".join(f"{k} {v}" for k, v in r["cpu_s"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
