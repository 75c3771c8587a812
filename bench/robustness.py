"""Benchmark: the deployment laws on the Fig. 2 sling under what the controller does not
know, a seeded Monte Carlo. Each run draws the plant's payload mass within +-20 % of the
mission's and its hub inertia within +-50 % (uniform), and its commands act 2 control
periods after the state they answer (core.simulate.Disturbance). Each law runs with the
controller as shipped, and with the delay declared (command_delay: 2) and the hub's
torque observer on (torque_observer_gain: 0.25). Prints one table.

    .venv/bin/python bench/robustness.py [--runs 200] [--seed 1] [--workers 2] [--json]

Peak tension is over the deployment and the following 4400 s, against the mission's
nominal m w^2 (L_f + r) and against the drawn payload's own; residual libration is the
largest tether angle from one libration period after the deployment to the run's end.
A run that went slack, wrapped its tether on the hub, missed its end state or did not
complete counts as failed (its peak as infinite), by cause in the last column.
Load-cell noise is not drawn: no law here reads the tension (only the supervisor does).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sling_ros.core.config import load_mission  # noqa: E402
from sling_ros.core.simulate import Disturbance, simulate  # noqa: E402
from sling_ros.core.study import failure  # noqa: E402

MISSION = ROOT / "config" / "paper_fig2.yaml"
EXTEND = 4400.0  # s
MASS, INERTIA, DELAY = 0.2, 0.5, 2  # the draws' half-widths (fractions) and the delay (periods)
LAWS = {"Eq. 7, constant angle (Fig. 2)": {}, "beta ramp (Fig. 4)": {"beta": 0.6},
        "damped": {"deploy_law": "damped"}}
CONTROLLERS = {"as shipped": {},
               "delay declared, observer": {"command_delay": DELAY, "torque_observer_gain": 0.25}}
GOAL = 1.10  # the damped law's 95th-percentile peak tension / nominal


def one(job: tuple[dict, float, float]) -> dict:
    overrides, mass_error, inertia_error = job
    ms = load_mission(MISSION, overrides)
    run = simulate(ms, extend=EXTEND, disturbance=Disturbance(mass_error, inertia_error, DELAY))
    sm, s = run.summary, run.series
    end = sm["mission_time_s"]
    period = 2.0 * math.pi / (ms.final_rate * math.sqrt(ms.hub_radius / ms.final_length))
    later = s["t"] >= end + period if math.isfinite(end) else np.zeros(len(s["t"]), bool)
    ok = sm["completed"] and bool(later.any())
    peak = sm["peak_tension_N"] / sm["nominal_tension_N"] if ok else math.inf
    return {"completed": ok, "peak": peak, "peak_own": peak / (1.0 + mass_error),
            "residual_deg": math.degrees(float(np.abs(s["phi"][later]).max())) if ok else math.inf,
            "deployment_s": end if ok else math.inf,
            "why": None if ok else failure(sm)[0] or "no libration period after it"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)  # drawn here, in order: the same for any workers
    draws = [(float(m), float(i)) for m, i in zip(rng.uniform(-MASS, MASS, args.runs),
                                                   rng.uniform(-INERTIA, INERTIA, args.runs))]
    rows = []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        for law, lo in LAWS.items():
            for controller, co in CONTROLLERS.items():
                out = list(pool.map(one, [({**lo, **co}, m, i) for m, i in draws], chunksize=4))
                done = [o for o in out if o["completed"]]
                q = {k: np.percentile([o[k] for o in out], [50, 95], method="inverted_cdf")
                     for k in
                     ("peak", "peak_own", "residual_deg", "deployment_s")}
                rows.append({"law": law, "controller": controller, "runs": len(out),
                             "completed": len(done),
                             **{f"{k}_p{p}": float(v[j]) for k, v in q.items()
                                for j, p in enumerate((50, 95))},
                             "failures": dict(Counter(o["why"] for o in out if o["why"]))})
                print(f"  {law}, {controller}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if args.json:
        print(json.dumps({"runs": args.runs, "seed": args.seed, "rows": rows}, indent=1))
        return 0
    print(f"Fig. 2 sling, {args.runs} runs (seed {args.seed}): mass +-{MASS:.0%}, inertia "
          f"+-{INERTIA:.0%} (uniform), commands {DELAY} periods late; {time.perf_counter() - t0:.0f} s")
    head = ("law", "controller", "complete", "peak/nom p50", "p95", "peak/own p95",
            "residual p95", "deployment p50", "p95", "failed")
    print(" | ".join(head))
    for r in rows:
        print(" | ".join([r["law"], r["controller"], f"{r['completed']}/{r['runs']}",
                          f"{r['peak_p50']:.3f}", f"{r['peak_p95']:.3f}", f"{r['peak_own_p95']:.3f}",
                          f"{r['residual_deg_p95']:.3g} deg", f"{r['deployment_s_p50']:.0f} s",
                          f"{r['deployment_s_p95']:.0f} s",
                          ", ".join(f"{n} {k}" for k, n in r["failures"].items()) or "—"]))
    damped = [r for r in rows if r["law"] == "damped"]
    own = min(r["peak_own_p95"] for r in damped)
    floor = float(np.percentile([1.0 + m for m, _ in draws], 95))
    print(f"goal: the damped law's p95 peak <= {GOAL} x nominal: {own:.3f} x the drawn payload's "
          f"own nominal ({'met' if own <= GOAL else 'NOT met'}); against the mission's nominal "
          f"{min(r['peak_p95'] for r in damped):.3f}, where the draws' own nominal tension alone "
          f"is {floor:.3f} x the mission's at p95")
    return 0


if __name__ == "__main__":
    sys.exit(main())
