"""`sling optimize`: the minimum-time schedule of a mission (core/optimize.py), each
family's best beside the mission as given, and the fastest written as a mission file."""
from __future__ import annotations

import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from datetime import datetime, timezone
from pathlib import Path

import yaml

from ..core.errors import ConfigError
from ..core.optimize import Point, Search, energy_bound, optimize
from ..core.summary import jsonable
from .study import _ignore_interrupts, base_mission
from .text import fmt_si, fmt_time


def cmd_optimize(args) -> int:
    from .main import output_file  # (main imports this module)
    base = base_mission(args)
    if args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: must be at least 1")
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out = output_file(args.out or f"optimized/{Path(args.config).stem}-{stamp}.yaml", "--out",
                      (".yaml", ".yml"))
    from tqdm import tqdm  # a bar on a terminal (stderr), silent otherwise
    runs = []
    try:
        with ProcessPoolExecutor(args.workers, initializer=_ignore_interrupts) as pool, tqdm(
                unit="run", file=sys.stderr, disable=None, dynamic_ncols=True) as bar:
            def checked(p: Point) -> None:
                runs.append(p)
                bar.update(1)
                bar.set_postfix_str(p.family)
            search = optimize(base, args.tension_limit, checked, pool)
    except KeyboardInterrupt:
        print(f"sling optimize: stopped by Ctrl-C after {len(runs)} closed-loop runs; nothing "
              "written", file=sys.stderr)
        return 130
    result = report(search, args, base)
    if search.fastest:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(mission_file(base, search, args), encoding="utf-8")
        result["file"] = str(out)
    print(json.dumps(jsonable(result), indent=2) if args.json else text(result))
    return 0 if search.fastest else 1


def report(search: Search, args, base: dict) -> dict:
    fastest, given = search.fastest, search.given.as_dict()
    result = {"config": str(args.config), "set": list(args.set),
              "tension_limit_N": search.tension_limit, "given": given,
              "families": {name: p and p.as_dict() for name, p in search.best.items()},
              "refused_by_planner": search.refused, "runs": len(search.checked),
              "energy_bound_s": energy_bound(base),
              "fastest": fastest and fastest.as_dict(), "file": None}
    if fastest:
        t = fastest.run["mission_time_s"]
        found = sorted((p for p in search.best.values() if p and p is not fastest),
                       key=lambda p: p.run["mission_time_s"])
        other = next((p for p in found if p.changes["scenario"] != fastest.changes["scenario"]),
                     None)
        result["margins_s"] = {  # how much faster the fastest is than each of these
            "the mission as given": given["mission_time_s"] - t if given["passed"] else None,
            **{f"the next family ({p.family})": p.run["mission_time_s"] - t
               for p in found[:1]},
            **{f"the best other scenario ({p.family})": p.run["mission_time_s"] - t
               for p in [other] if p and p is not found[0]}}
    return result


def keys_text(changes: dict) -> str:
    return " ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                    for k, v in changes.items()) or "(the mission file)"


def text(r: dict) -> str:
    limit = r["tension_limit_N"]
    lines = [f"Optimize {r['config']}: " + (f"peak tension within {fmt_si(limit, 'N')}"
                                            if limit else "no tension limit")
             + f"; {r['runs']} closed-loop runs",
             f"  {'schedule':<22}{'planned':>24}{'run':>24}{'peak tension':>14}  keys / why not"]

    def row(name, p):
        if p is None:
            return f"  {name:<22}{'no schedule passed':>24}"
        why = p["why"] and f"  NOT PASSED: {p['why']}"
        return (f"  {name:<22}{fmt_time(p['planned_s']):>24}{fmt_time(p['mission_time_s']):>24}"
                f"{fmt_si(p['peak_tension_N'], 'N'):>14}  {why or keys_text(p['changes'])}")
    lines.append(row("as given", r["given"]))
    lines += [row(name, p) for name, p in r["families"].items()]
    f = r["fastest"]
    if f is None:
        lines.append("  no schedule passed its closed-loop check")
        return "\n".join(lines)
    lines.append(f"  fastest: {f['family']}, {fmt_time(f['mission_time_s'])}")
    if r["energy_bound_s"]:
        lines.append(f"    {fmt_time(f['mission_time_s'] - r['energy_bound_s'])} above the final "
                     f"kinetic energy over the power, {fmt_time(r['energy_bound_s'])}, which no "
                     "schedule can beat")
    for what, margin in r["margins_s"].items():
        if margin is not None:
            lines.append(f"    {fmt_time(margin)} faster than {what}")
    lines.append(f"  wrote {r['file']}")
    return "\n".join(lines)


def mission_file(base: dict, search: Search, args) -> str:
    f = search.fastest
    head = (f"# sling optimize --config {args.config}"
            + "".join(f" --set {s}" for s in args.set)
            + (f" --tension-limit {args.tension_limit:g}" if args.tension_limit else "")
            + f"\n# fastest schedule: {f.family}, planned {f.planned_s:.6g} s, closed-loop "
              f"{f.run['mission_time_s']:.6g} s, peak tension {f.run['peak_tension_N']:.6g} N\n")
    return head + yaml.safe_dump({**base, **f.changes}, sort_keys=False)


def add_optimize_command(command) -> None:
    """The `sling optimize` subcommand (`command`: main's subparser maker)."""
    from .main import _mission_args
    p = command("optimize", "the minimum-time schedule over the phase parameters (scenario, "
                            "hub rates, angle profile, deployment law): planned, then checked "
                            "in the closed loop; each family's best beside the mission as given",
                epilog="exit codes: 0 a schedule passed (written to --out), 1 none did, 2 a "
                       "configuration error")
    _mission_args(p)
    p.add_argument("--tension-limit", type=float, default=None, metavar="N",
                   help="the peak tension a schedule may reach over the mission and one "
                        "libration period after it (default: none)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="W",
                   help="worker processes for the plans")
    p.add_argument("--out", metavar="FILE.yaml",
                   help="the fastest schedule's mission file (default: "
                        "optimized/<config>-<UTC time>.yaml)")
    p.set_defaults(func=cmd_optimize)
