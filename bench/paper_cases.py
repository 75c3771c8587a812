"""Benchmark: the four paper cases through `sling simulate` at their shipped
control periods. Prints one table: steps, the simulation's own time (in
process) and the whole command's wall time (interpreter start, imports, run).

    .venv/bin/python bench/paper_cases.py [--json]

Target (issue 2): all four simulations together under 2 s on the 2-core machine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sling_ros.core.config import load_mission  # noqa: E402
from sling_ros.core.simulate import simulate  # noqa: E402

CASES = (("paper_fig2", 4400.0), ("paper_fig4", 0.0), ("paper_fig5", 0.0), ("paper_fig6", 0.0))
TARGET_S = 2.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    sling = str(Path(sys.executable).parent / "sling")
    rows = []
    for name, extend in CASES:
        path = ROOT / "config" / f"{name}.yaml"
        ms = load_mission(path)
        t0 = time.perf_counter()
        run = simulate(ms, extend=extend)
        sim_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        subprocess.run([sling, "simulate", "--config", str(path), "--extend", str(extend), "--json"],
                       check=True, capture_output=True)
        cli_s = time.perf_counter() - t0
        rows.append({"case": name, "control_period_s": ms.control_period, "steps": run.steps,
                     "simulation_s": sim_s, "command_wall_s": cli_s,
                     "us_per_step": 1e6 * sim_s / run.steps})
    total = sum(r["simulation_s"] for r in rows)
    if args.json:
        print(json.dumps({"rows": rows, "total_simulation_s": total, "target_s": TARGET_S}))
        return 0
    load = os.getloadavg()[0]
    print(f"paper cases, `sling simulate` at shipped control periods "
          f"(load average {load:.2f}, {os.cpu_count()} cores)")
    print("| case | control period (s) | steps | simulation (s) | µs/step | command wall (s) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['control_period_s']:g} | {r['steps']} | {r['simulation_s']:.2f} "
              f"| {r['us_per_step']:.0f} | {r['command_wall_s']:.2f} |")
    cli_total = sum(r["command_wall_s"] for r in rows)
    print(f"| all four | | {sum(r['steps'] for r in rows)} | {total:.2f} | | {cli_total:.2f} |")
    print(f"target: simulations together < {TARGET_S:g} s -> "
          f"{'met' if total < TARGET_S else 'NOT met'} ({total / TARGET_S:.2f} x target)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
