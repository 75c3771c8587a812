"""`sling report RUN_OR_BAG [--out DIR] [--compare]`: a recorded run as the
paper's figures and a summary (Markdown and JSON), from the bag alone.

The numbers come from the recorded state stream through the same core code the
supervisor runs live (PhaseSequence, MeasuredRun), so they equal its summary.
`--compare` overlays the offline prediction for the recorded mission.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..core.errors import SlingError
from ..core.phases import PhaseSequence, prepare
from ..core.simulate import simulate
from ..core.summary import jsonable
from ..core.supervision import TELEMETRY, MeasuredRun, MissionStart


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


def report(path: Path, out: Path | None, compare: bool) -> dict:
    from .figures import plot_mission, plot_telemetry
    bag, run_dir = locate(path)
    run, setup, samples, offset = mission_samples(bag)
    mission, live = run.mission, run.summary
    measured, summary = measure(setup, samples)
    summary["steps"] = measured.samples - 1  # as the supervisor counts them
    out = out or ((run_dir or bag.parent) / "report")
    out.mkdir(parents=True, exist_ok=True)
    series = measured.series()
    reference = None
    result = {"bag_path": str(bag), "summary": summary,
              "supervisor_events": (live or {}).get("events", []),
              "live_outcome": (live or {}).get("outcome"),
              "recovered_files": run.recovery.completed,
              "still_recording": run.recovery.still_recording}
    if compare:
        offline = simulate(setup)
        reference = offline.series
        result["offline"] = offline.summary
        result["differences"] = differences(summary, offline.summary)
    limits = {"tension warn": (live or {}).get("tension_warn_N"),
              "tension trip": (live or {}).get("tension_trip_N")}
    figure = plot_mission(series, summary["phases"], out / "mission.png",
                          f"Recorded run: scenario {mission.scenario}, {len(samples)} samples",
                          tension_limits=limits, reference=reference)
    result["figure"] = str(figure)
    files = ["mission.png", "summary.md", "summary.json"]
    if run.telemetry:  # what the supervisor derived live (bags from before it have none)
        t = np.array([ns / 1e9 - offset for ns, _ in run.telemetry])
        fields = {k: np.array([f[k] for _, f in run.telemetry]) for k in TELEMETRY}
        result["telemetry_figure"] = str(plot_telemetry(
            t, fields, summary["phases"], out / "telemetry.png",
            f"Live telemetry: scenario {mission.scenario}, {len(t)} samples"))
        result["telemetry"] = telemetry_summary(fields)
        files.insert(1, "telemetry.png")
    (out / "summary.json").write_text(json.dumps(jsonable(result), indent=2))
    (out / "summary.md").write_text(markdown(result))
    result["files"] = [str(out / n) for n in files]
    return result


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


KEYS = ("mission_time_s", "peak_tension_N", "final_kinetic_energy_J", "input_energy_J",
        "tether_braking_energy_J")


def differences(run: dict, offline: dict) -> dict:
    diff = {k: {"run": run[k], "offline": offline[k], "difference": run[k] - offline[k]}
            for k in KEYS}
    for a, b in zip(run["phases"], offline["phases"]):
        diff[f"{a['name']}_duration_s"] = {"run": a["duration_s"], "offline": b["duration_s"],
                                           "difference": a["duration_s"] - b["duration_s"]}
    return diff


def markdown(result: dict) -> str:
    s = result["summary"]
    lines = [f"# Recorded run: scenario {s['scenario']}", "", f"Bag: `{result['bag_path']}`", ""]
    if result["recovered_files"]:
        lines += [f"The recorder did not close the bag: {', '.join(result['recovered_files'])} "
                  "completed from what it had flushed.", ""]
    if result["still_recording"]:
        lines += [f"Still being recorded: {', '.join(result['still_recording'])} (not read).", ""]
    lines += ["| phase | start (s) | duration (s) | motor energy (J) |", "|---|---|---|---|"]
    lines += [f"| {p['name']} | {p['start_s']:.3f} | {p['duration_s']:.3f} | "
              f"{p['input_energy_J']:.6g} |" for p in s["phases"]]
    lines += ["", "| quantity | value |", "|---|---|"]
    lines += [f"| {k} | {s[k]:.6g} |" for k in KEYS + ("peak_tension_time_s", "nominal_tension_N")
              if isinstance(s[k], float) and math.isfinite(s[k])]
    if result.get("differences"):
        lines += ["", "Against the offline prediction:", "",
                  "| quantity | run | offline | difference |", "|---|---|---|---|"]
        lines += [f"| {k} | {v['run']:.6g} | {v['offline']:.6g} | {v['difference']:.3g} |"
                  for k, v in result["differences"].items()]
    if result.get("telemetry"):
        lines += ["", "Live telemetry (the supervisor's, as recorded):", "",
                  "| quantity | value |", "|---|---|"]
        lines += [f"| {k} | {v:.6g} |" for k, v in result["telemetry"].items()]
    if result["supervisor_events"]:
        lines += ["", "Supervisor events:", ""]
        lines += [f"- t = {e['t_s'] if e['t_s'] is not None else '—'} s: {e['event']}"
                  for e in result["supervisor_events"]]
    return "\n".join(lines) + "\n"
