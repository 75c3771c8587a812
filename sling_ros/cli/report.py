"""`sling report RUN_OR_BAG [--out DIR] [--compare]`: a recorded run as the
paper's figures and a summary (Markdown and JSON), from the bag alone.

The numbers come from the recorded state stream through the same core code the
supervisor runs live (PhaseTracker, MeasuredRun), so they equal its summary.
`--compare` overlays the offline prediction for the recorded mission.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import yaml

from ..core.config import mission_from_dict, read_yaml
from ..core.errors import SlingError
from ..core.model import SlingState
from ..core.scenarios import COMPLETE
from ..core.simulate import jsonable, simulate
from ..core.supervision import MeasuredRun, PhaseTracker, mission_clock_offset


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


def read_run(bag: Path):
    """(mission, state samples [(t, state, torque, tension)], last supervisor summary)."""
    from rosbags.highlevel import AnyReader

    from ..recording import TYPESTORE
    from ..ros import convert, names
    try:
        with AnyReader([bag], default_typestore=TYPESTORE) as reader:
            custom = yaml.safe_load((bag / "metadata.yaml").read_text())
            custom = (custom.get("rosbag2_bagfile_information", {}).get("custom_data") or {})
            if "sling.mission" not in custom:
                raise ReportError(f"{bag}: the bag holds no sling mission (custom_data "
                                  "'sling.mission'); was it written by sling_recorder?")
            mission = mission_from_dict(read_yaml(custom["sling.mission"]))
            topics = ["/" + t for t in (names.STATE, names.COMMAND, names.SUMMARY)]
            wanted = [c for c in reader.connections if c.topic in topics]
            samples, summary, start = {}, None, None
            for conn, _, raw in reader.messages(connections=wanted):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic == "/" + names.SUMMARY:
                    summary = json.loads(msg.data)
                    continue
                ns = convert.stamp_ns(msg.header.stamp)
                if conn.topic == "/" + names.COMMAND:
                    start = ns if start is None else min(start, ns)
                    continue
                i = {n: k for k, n in enumerate(msg.name)}
                hub, reel, swing = (i[j] for j in names.STATE_JOINTS)
                p, v, e = msg.position, msg.velocity, msg.effort
                samples[ns] = (ns / 1e9, SlingState(p[hub], v[hub], p[swing], v[swing], p[reel],
                                                    v[reel]), e[hub], e[reel])
    except ReportError:
        raise
    except Exception as exc:  # rosbags raises its own errors for truncated or foreign files
        raise ReportError(f"{bag}: cannot read the bag: {exc}") from None
    # as the supervisor does: the mission starts with the state the first command
    # answers, and its times are mission times
    kept = sorted(k for k in samples if start is None or k >= start)
    if not kept:
        raise ReportError(f"{bag}: the bag holds no {names.STATE} messages of the mission")
    offset = 0.0 if start is None else mission_clock_offset(mission, start)
    return mission, [(samples[k][0] - offset, *samples[k][1:]) for k in kept], summary


def measure(mission, samples):
    """The supervisor's view of the samples, up to the mission's end."""
    tracker, measured = PhaseTracker(mission), MeasuredRun(mission)
    for t, state, torque, tension in samples:
        measured.add(t, state, torque, tension)
        if tracker.update(t, state) == COMPLETE:
            break
    return measured, measured.summary(tracker.transitions)


def report(path: Path, out: Path | None, compare: bool) -> dict:
    from .figures import plot_mission
    bag, run_dir = locate(path)
    mission, samples, live = read_run(bag)
    measured, summary = measure(mission, samples)
    summary["steps"] = len(measured.rows) - 1  # as the supervisor counts them
    out = out or ((run_dir or bag.parent) / "report")
    out.mkdir(parents=True, exist_ok=True)
    series = measured.series()
    reference = None
    result = {"bag_path": str(bag), "summary": summary,
              "supervisor_events": (live or {}).get("events", []),
              "live_outcome": (live or {}).get("outcome")}
    if compare:
        offline = simulate(mission)
        reference = offline.series
        result["offline"] = offline.summary
        result["differences"] = differences(summary, offline.summary)
    limits = {"tension warn": (live or {}).get("tension_warn_N"),
              "tension trip": (live or {}).get("tension_trip_N")}
    figure = plot_mission(series, summary["phases"], out / "mission.png",
                          f"Recorded run: scenario {mission.scenario}, {len(samples)} samples",
                          tension_limits=limits, reference=reference)
    result["figure"] = str(figure)
    (out / "summary.json").write_text(json.dumps(jsonable(result), indent=2))
    (out / "summary.md").write_text(markdown(result))
    result["files"] = [str(out / n) for n in ("mission.png", "summary.md", "summary.json")]
    return result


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
    lines = [f"# Recorded run: scenario {s['scenario']}", "", f"Bag: `{result['bag_path']}`", "",
             "| phase | start (s) | duration (s) | motor energy (J) |", "|---|---|---|---|"]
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
    if result["supervisor_events"]:
        lines += ["", "Supervisor events:", ""]
        lines += [f"- t = {e['t_s'] if e['t_s'] is not None else '—'} s: {e['event']}"
                  for e in result["supervisor_events"]]
    return "\n".join(lines) + "\n"
