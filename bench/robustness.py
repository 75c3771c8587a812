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
complete counts as failed (its peak as infinite), by cause in the failed column.

No law reads the load cell; the supervisor does. Its noise (white, 1 % of the nominal
tension, seeded per run) is therefore judged where it lands: each completed run's
tension, read through that noise and the rest of its states, goes through the
supervisor's protection as the node runs it (core.safety, the default envelope around
the mission's own offline prediction, the phases tracked on the measured states). The
supervisor columns count the completed runs that turned WARN and that tripped:
clean, a noise-free load cell; noisy, the noisy one with its noise not declared
(load_cell_noise 0), as the supervisor shipped before it had the key; declared, the
noise declared; filtered, declared and through a filter of FILTER_PERIODS control
periods. The trips' kinds are listed below the table. Then a slack tether: from
halfway through each completed run's deployment the cell reads its noise alone, and
the last column gives how many of those the supervisor found slack, and the latest
it took to (declared, unfiltered).
"""
from __future__ import annotations

import argparse
import dataclasses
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
from sling_ros.core.phases import MissionSetup, PhaseSequence, prepare  # noqa: E402
from sling_ros.core.safety import Envelope, Prediction, Protection  # noqa: E402
from sling_ros.core.simulate import Disturbance, simulate, state_at  # noqa: E402
from sling_ros.core.study import failure  # noqa: E402

MISSION = ROOT / "config" / "paper_fig2.yaml"
EXTEND = 4400.0  # s
MASS, INERTIA, DELAY = 0.2, 0.5, 2  # the draws' half-widths (fractions) and the delay (periods)
LAWS = {"Eq. 7, constant angle (Fig. 2)": {}, "beta ramp (Fig. 4)": {"beta": 0.6},
        "damped": {"deploy_law": "damped"}}
CONTROLLERS = {"as shipped": {},
               "delay declared, observer": {"command_delay": DELAY, "torque_observer_gain": 0.25}}
GOAL = 1.10  # the damped law's 95th-percentile peak tension / nominal
NOISE = 0.01  # the load cell's white noise, a fraction of the nominal tension (sd)
FILTER_PERIODS = 5  # the supervisor's tension filter time in the last column (periods)
SUPERVISORS = ("clean", "noisy", "declared", "filtered")  # the cell's reading, noise, filter


def supervised(envelope: Envelope, p: Prediction, setup: MissionSetup, s: dict,
               tension: np.ndarray) -> tuple[bool, float | None, str | None]:
    """(turned WARN, when it tripped, the trip's kind) of the supervisor's protection
    over a run's states with this load-cell reading."""
    protection, tracker, warned = Protection(envelope, p), PhaseSequence(setup), False
    for k in range(len(s["t"])):
        t, state = float(s["t"][k]), state_at(s, k)
        ph, tau = tracker.update(t, state)
        if protection.update(t, state, float(tension[k]), (ph.name, tau)):
            break
        warned = warned or (protection.filtered or 0.0) >= envelope.tension_warn
    why = protection.reason and protection.reason.split(":")[0].split(" ")[0]
    return warned, protection.tripped_at, why


def one(job: tuple[dict, float, float, Envelope, Prediction, int]) -> dict:
    overrides, mass_error, inertia_error, envelope, prediction, seed = job
    ms = load_mission(MISSION, overrides)
    setup = prepare(ms)
    run = simulate(setup, extend=EXTEND, disturbance=Disturbance(mass_error, inertia_error, DELAY))
    sm, s = run.summary, run.series
    end = sm["mission_time_s"]
    later = (s["t"] >= end + ms.libration_period if math.isfinite(end)
             else np.zeros(len(s["t"]), bool))
    ok = sm["completed"] and bool(later.any())
    peak = sm["peak_tension_N"] / sm["nominal_tension_N"] if ok else math.inf
    deployment = next((ph for ph in sm["phases"] if ph["name"] == "deployment"), None)
    t_slack = (deployment["start_s"] + 0.5 * deployment["duration_s"]) if ok else math.nan
    sd = NOISE * sm["nominal_tension_N"]
    noise = np.random.default_rng(seed).normal(0.0, sd, len(s["t"]))
    declared = dataclasses.replace(envelope, load_cell_noise=sd)
    readings = {"clean": (envelope, s["tension"]), "noisy": (envelope, s["tension"] + noise),
                "declared": (declared, s["tension"] + noise),
                "filtered": (dataclasses.replace(
                    declared, tension_filter_time=FILTER_PERIODS * ms.control_period),
                    s["tension"] + noise)}
    judged = {k: supervised(e, prediction, setup, s, reading) if ok else (False, None, None)
              for k, (e, reading) in readings.items()}
    # the tether slack from halfway through the deployment: s until the supervisor trips
    # on it (inf: never); None when it tripped before, or the run did not complete
    slack_found, before = None, judged["declared"][1]
    if ok and (before is None or before >= t_slack):
        cut = np.where(s["t"] >= t_slack, noise, s["tension"] + noise)
        _, tripped, why = supervised(declared, prediction, setup, s, cut)
        slack_found = tripped - t_slack if why == "slack" else math.inf
    return {"completed": ok, "peak": peak, "peak_own": peak / (1.0 + mass_error),
            "residual_deg": math.degrees(float(np.abs(s["phi"][later]).max())) if ok else math.inf,
            "deployment_s": end if ok else math.inf,
            "why": None if ok else failure(sm)[0] or "no libration period after it",
            "slack_found_s": slack_found,
            **{f"{what}_{k}": v for k, (w, t, why) in judged.items()
               for what, v in (("warned", w), ("tripped", t is not None), ("why", why))}}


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
                ms = load_mission(MISSION, {**lo, **co})
                prediction = Prediction(prepare(ms))
                envelope = Envelope.around(prediction)  # as the supervisor's
                jobs = [({**lo, **co}, m, i, envelope, prediction, args.seed * 100_000 + k)
                        for k, (m, i) in enumerate(draws)]
                out = list(pool.map(one, jobs, chunksize=4))
                done = [o for o in out if o["completed"]]
                q = {k: np.percentile([o[k] for o in out], [50, 95], method="inverted_cdf")
                     for k in
                     ("peak", "peak_own", "residual_deg", "deployment_s")}
                rows.append({"law": law, "controller": controller, "runs": len(out),
                             "completed": len(done),
                             **{f"{k}_p{p}": float(v[j]) for k, v in q.items()
                                for j, p in enumerate((50, 95))},
                             "failures": dict(Counter(o["why"] for o in out if o["why"])),
                             "slack_cut": len(cut := [o["slack_found_s"] for o in done
                                                      if o["slack_found_s"] is not None]),
                             "slack_found": sum(math.isfinite(c) for c in cut),
                             "slack_found_max_s": max(cut, default=math.nan),
                             **{f"{what}_{k}": sum(bool(o[f"{what}_{k}"]) for o in out)
                                for what in ("warned", "tripped") for k in SUPERVISORS},
                             "trips": {k: dict(Counter(o[f"why_{k}"] for o in out
                                                       if o[f"why_{k}"])) for k in SUPERVISORS}})
                print(f"  {law}, {controller}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if args.json:
        print(json.dumps({"runs": args.runs, "seed": args.seed, "rows": rows}, indent=1))
        return 0
    print(f"Fig. 2 sling, {args.runs} runs (seed {args.seed}): mass +-{MASS:.0%}, inertia "
          f"+-{INERTIA:.0%} (uniform), commands {DELAY} periods late, load cell +-{NOISE:.0%} "
          f"of nominal (white); {time.perf_counter() - t0:.0f} s")
    head = ("law", "controller", "complete", "peak/nom p50", "p95", "peak/own p95",
            "residual p95", "deployment p50", "p95", "failed",
            "WARN " + "/".join(SUPERVISORS), "trip " + "/".join(SUPERVISORS), "slack found")
    print(" | ".join(head))
    for r in rows:
        print(" | ".join([r["law"], r["controller"], f"{r['completed']}/{r['runs']}",
                          f"{r['peak_p50']:.3f}", f"{r['peak_p95']:.3f}", f"{r['peak_own_p95']:.3f}",
                          f"{r['residual_deg_p95']:.3g} deg", f"{r['deployment_s_p50']:.0f} s",
                          f"{r['deployment_s_p95']:.0f} s",
                          ", ".join(f"{n} {k}" for k, n in r["failures"].items()) or "—",
                          "/".join(str(r[f"warned_{k}"]) for k in SUPERVISORS),
                          "/".join(str(r[f"tripped_{k}"]) for k in SUPERVISORS),
                          f"{r['slack_found']}/{r['slack_cut']} within "
                          f"{r['slack_found_max_s']:.3g} s" if r["slack_cut"] else "—"]))
    for r in rows:
        trips = "; ".join(f"{k}: " + ", ".join(f"{n} {why}" for why, n in c.items())
                          for k, c in r["trips"].items() if c)
        if trips:
            print(f"  trips, {r['law']}, {r['controller']}: {trips}")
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
