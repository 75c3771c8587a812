"""`sling report RUN_OR_BAG [--out DIR] [--compare] [--layout full|paper]`: a
recorded run as figures (PNG, SVG, PDF) and a summary (Markdown and JSON), from
the bag alone.

The numbers come from the recorded state stream through the same core code the
supervisor runs live (PhaseSequence, MeasuredRun), so they equal its summary.
`--compare` draws the offline prediction for the recorded mission beside it,
with a residual panel per quantity and relative differences in the table.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..core.config import SCHEMA
from ..core.errors import SlingError
from ..core.phases import PhaseSequence, prepare
from ..core.simulate import simulate
from ..core.summary import jsonable
from ..core.supervision import TELEMETRY, MeasuredRun, MissionStart
from .text import fmt_si, fmt_time


class ReportError(SlingError):
    pass


def locate(path: Path) -> tuple[Path, Path | None]:
    """(bag directory, run directory or None) for a run directory or a bag directory."""
    if not path.exists():
        raise ReportError(f"{path}: no such file or directory")
    if path.is_dir() and (path / "bag" / "metadata.yaml").exists():
        return path / "bag", path
    if path.is_dir() and (path / "metadata.yaml").exists():
        return path, None
    if path.is_dir():
        raise ReportError(f"{path}: neither a run directory (with bag/) nor a rosbag2 bag "
                          "(no metadata.yaml)")
    raise ReportError(f"{path}: a file, not a run directory or a rosbag2 bag directory")


def measure(setup, samples):
    """The supervisor's view of the samples (in mission time), up to the mission's end."""
    tracker, measured = PhaseSequence(setup), MeasuredRun(setup)
    for s in samples:
        measured.add(s.t, s.state, s.torque, s.tension)
        tracker.update(s.t, s.state)
        if tracker.complete:
            break
    return measured, measured.summary(tracker.transitions)


def mission_samples(bag: Path):
    """(the recorded run, its MissionSetup, its samples in mission time): as the
    supervisor takes them, from the state the first command answers."""
    from ..recording.reader import read_run
    from ..ros import names
    run = read_run(bag)
    setup = prepare(run.mission)
    start = MissionStart(setup)
    for sample in run.states:
        start.add(sample)
    samples = start.begin(run.first_command_ns)
    if not samples:
        raise ReportError(f"{bag}: the bag holds no {names.STATE} messages of the mission")
    return run, setup, samples, start.offset


FORMATS = (".png", ".svg", ".pdf")
LAYOUTS = ("full", "paper")


def report(path: Path, out: Path | None, compare: bool, layout: str = "full",
           formats: tuple[str, ...] = FORMATS) -> dict:
    from .figures import plot_mission, plot_telemetry
    bag, run_dir = locate(path)
    run, setup, samples, offset = mission_samples(bag)
    mission, live = run.mission, run.summary or {}
    measured, summary = measure(setup, samples)
    summary["steps"] = measured.samples - 1  # as the supervisor counts them
    out = out or ((run_dir or bag.parent) / "report")
    out.mkdir(parents=True, exist_ok=True)
    series = measured.series()
    mode = live.get("run_mode") or _run_mode(run_dir)
    events = list(live.get("events", []))
    events += [{"t_s": t - offset, "event": "watchdog: the simulator held the sling"}
               for t in run.watchdog_s if math.isfinite(t)]
    events.sort(key=lambda e: -math.inf if e["t_s"] is None else e["t_s"])
    result = {"bag_path": str(bag), "mode": mode, "summary": summary,
              "supervisor_events": live.get("events", []), "events": events,
              "live_outcome": live.get("outcome"), "violations": live.get("violations", []),
              "mission": mission.to_dict(),
              "recovered_files": run.recovery.completed,
              "still_recording": run.recovery.still_recording}
    reference = None
    if compare:
        offline = simulate(setup)
        reference = offline.series
        result["offline"] = offline.summary
        result["differences"] = differences(summary, offline.summary)
    answered = sorted((ns, c) for ns, c in run.commands.items()
                      if run.first_command_ns is not None and ns >= run.first_command_ns)
    commands = {"t": np.array([ns / 1e9 - offset for ns, _ in answered]),
                "torque": np.array([c[0] for _, c in answered]),
                "winch_rate": np.array([c[1] for _, c in answered])} if answered else None
    nominal = {"tension": summary.get("nominal_tension_N")}
    fields = None
    if run.telemetry:  # what the supervisor derived live (bags from before it have none)
        nominal["t"] = np.array([ns / 1e9 - offset for ns, _ in run.telemetry])
        fields = {k: np.array([f[k] for _, f in run.telemetry]) for k in TELEMETRY}
        nominal["phi"] = fields["tether_angle_nominal_rad"]
    power = ("unlimited power" if mission.unlimited_power
             else f"P = {fmt_si(mission.power_limit, 'W')}")
    title = (f"Scenario {mission.scenario} ({power}), {mode or 'mode unknown'}, "
             f"{live.get('outcome') or 'no live outcome'}, control period "
             f"{fmt_si(mission.control_period, 's')}")
    limits = {"tension warn": live.get("tension_warn_N"),
              "tension trip": live.get("tension_trip_N")}
    written = plot_mission(series, summary["phases"], [out / f"mission{f}" for f in formats],
                           title, tension_limits=limits, reference=reference, commands=commands,
                           events=events, nominal=nominal, layout=layout,
                           unlimited_power=mission.unlimited_power)
    result["figure"] = str(written[0])
    if fields is not None:
        written += plot_telemetry(nominal["t"], fields, summary["phases"],
                                  [out / f"telemetry{f}" for f in formats],
                                  f"Live telemetry — {title}", events=events)
        result["telemetry_figure"] = str(out / f"telemetry{formats[0]}")
        result["telemetry"] = telemetry_summary(fields)
    result["title"] = title
    (out / "summary.json").write_text(json.dumps(jsonable(result), indent=2))
    (out / "summary.md").write_text(markdown(result))
    result["files"] = [str(p) for p in written] + [str(out / "summary.md"),
                                                   str(out / "summary.json")]
    return result


def _run_mode(run_dir: Path | None) -> str | None:
    """The run mode `sling run` wrote in the run directory's summary.json (for bags
    from before the supervisor's summary said it)."""
    try:
        return json.loads((run_dir / "summary.json").read_text()).get("mode")
    except (OSError, TypeError, ValueError):
        return None


def telemetry_summary(fields: dict) -> dict:
    """Peaks of the live errors and the latency, from the recorded telemetry."""
    def peak(key):
        finite = np.abs(fields[key][np.isfinite(fields[key])])
        return float(finite.max()) if finite.size else math.nan
    latency = fields["latency_s"][np.isfinite(fields["latency_s"])]
    return {"samples": len(fields["power_W"]),
            "peak_power_W": peak("power_W"),
            "peak_tether_angle_error_rad": peak("tether_angle_error_rad"),
            "peak_tracking_error": peak("tracking_error"),
            "latency_p99_ms": float(np.percentile(latency, 99) * 1e3) if latency.size else math.nan}


# summary keys shown: (what, unit)
KEYS = {"mission_time_s": ("mission time", "s"), "peak_tension_N": ("peak tension", "N"),
        "peak_tension_time_s": ("peak tension at", "s"),
        "nominal_tension_N": ("nominal tension", "N"),
        "final_kinetic_energy_J": ("final kinetic energy", "J"),
        "input_energy_J": ("motor input energy", "J"),
        "tether_braking_energy_J": ("tether braking energy", "J"),
        "final_hub_rate_rad_s": ("final hub rate", "rad/s"),
        "final_length_m": ("final tether length", "m")}
COMPARED = ("mission_time_s", "peak_tension_N", "final_kinetic_energy_J", "input_energy_J",
            "tether_braking_energy_J")
TELEMETRY_KEYS = {"samples": ("samples", ""), "peak_power_W": ("peak motor power", "W"),
                  "peak_tether_angle_error_rad": ("peak tether angle error", "rad"),
                  "peak_tracking_error": ("peak tracking error", ""),
                  "latency_p99_ms": ("state->command latency p99", "ms")}


def differences(run: dict, offline: dict) -> dict:
    """Run against offline, absolute and relative (to the offline value)."""
    pairs = {k: (run[k], offline[k]) for k in COMPARED}
    for a, b in zip(run["phases"], offline["phases"]):
        pairs[f"{a['name']}_duration_s"] = (a["duration_s"], b["duration_s"])
    return {k: {"run": r, "offline": o, "difference": r - o,
                "relative": (r - o) / abs(o) if o else math.nan} for k, (r, o) in pairs.items()}


def described(key: str) -> tuple[str, str]:
    """(what, unit) of a summary or difference key."""
    if key in KEYS:
        return KEYS[key]
    if key.endswith("_duration_s"):
        return f"{key[:-len('_duration_s')]} duration", "s"
    return key, ""


def percent(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{100 * x:+.3g} %"


def _value(x, unit: str) -> str:
    if unit == "s":
        return fmt_time(x)
    return fmt_si(x, unit) if unit else ("—" if x is None else f"{x:.4g}")


def markdown(result: dict) -> str:
    s = result["summary"]
    lines = [f"# Recorded run: {result['title']}", "", f"Bag: `{result['bag_path']}`", ""]
    if result["recovered_files"]:
        lines += [f"The recorder did not close the bag: {', '.join(result['recovered_files'])} "
                  "completed from what it had flushed.", ""]
    if result["still_recording"]:
        lines += [f"Still being recorded: {', '.join(result['still_recording'])} (not read).", ""]
    outcome = result["live_outcome"] or "not known (no supervisor summary in the bag)"
    lines += [f"**Outcome: {outcome}**" + (", with these violations:" if result["violations"]
                                          else ""), ""]
    if result["violations"]:
        lines += [f"- {v}" for v in result["violations"]] + [""]
    lines += [f"![the run]({Path(result['figure']).name})", ""]
    if result.get("telemetry_figure"):
        lines += [f"![live telemetry]({Path(result['telemetry_figure']).name})", ""]
    lines += ["## Phases", "", "| phase | start | duration | motor energy |", "|---|---|---|---|"]
    lines += [f"| {p['name']} | {fmt_time(p['start_s'])} | {fmt_time(p['duration_s'])} | "
              f"{fmt_si(p['input_energy_J'], 'J')} |" for p in s["phases"]]
    lines += ["", "## The run", "", "| quantity | value |", "|---|---|"]
    lines += [f"| {what} | {_value(s.get(k), u)} |" for k, (what, u) in KEYS.items() if k in s]
    if result.get("differences"):
        lines += ["", "## Against the offline prediction", "",
                  "| quantity | run | offline | difference | relative |", "|---|---|---|---|---|"]
        for k, v in result["differences"].items():
            what, u = described(k)
            lines.append(f"| {what} | {_value(v['run'], u)} | {_value(v['offline'], u)} | "
                         f"{_value(v['difference'], u)} | {percent(v['relative'])} |")
    if result.get("telemetry"):
        lines += ["", "## Live telemetry (the supervisor's, as recorded)", "",
                  "| quantity | value |", "|---|---|"]
        lines += [f"| {TELEMETRY_KEYS[k][0]} | {_value(v, TELEMETRY_KEYS[k][1])} |"
                  for k, v in result["telemetry"].items()]
    if result["events"]:
        lines += ["", "## Events", ""]
        lines += [f"- {'at start-up' if e['t_s'] is None else 't = ' + fmt_time(e['t_s'])}: "
                  f"{e['event']}" for e in result["events"]]
    lines += ["", "## Mission parameters", "", "| key | value | unit |", "|---|---|---|"]
    units = {p.name: p.unit for p in SCHEMA}
    lines += [f"| {k} | {v} | {units.get(k, '') or '—'} |" for k, v in result["mission"].items()]
    return "\n".join(lines) + "\n"
