"""Paper-style mission figures (matplotlib, no display needed)."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
matplotlib.rcParams["svg.fonttype"] = "none"  # SVG text stays text: searchable, editable
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ..core.study import key_kind, key_unit  # noqa: E402

from ..core.vocabulary import DEPLOYMENT, FINAL_SPIN, INITIAL_SPIN, SETTLING  # noqa: E402

PHASE_COLOURS = {INITIAL_SPIN: "#f2e6d9", DEPLOYMENT: "#dcebf7", FINAL_SPIN: "#e3f2dc",
                 SETTLING: "#efe3f2"}


def _time_axis(t: np.ndarray) -> tuple[np.ndarray, str]:
    span = float(t[-1] - t[0]) if len(t) else 0.0
    return (t / 3600.0, "time (h)") if span > 4 * 3600 else (t, "time (s)")


# the run, the offline prediction and the limits: told apart by colour and line
RUN, PREDICTION, COMMANDED, NOMINAL = "C0", "0.35", "C2", "k"
WARN, TRIP = "C1", "C3"
EVENT_COLOURS = {"hold": "C1", "trip": "C3", "reset": "C4", "resume": "C2", "run": "C2",
                 "abort": "C3", "watchdog": "C3", "degraded": "C1", "failed": "C3",
                 "tripped": "C3", "complete": "C2", "plant": "C3", "held": "C1"}


def _save(fig, paths) -> list[Path]:
    out = []
    for p in [paths] if isinstance(paths, (str, Path)) else paths:
        p = Path(p)
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=110)
        out.append(p)
    plt.close(fig)
    return out


def _shade(ax, phases, scale) -> None:
    for ph in phases:
        if math.isfinite(ph["duration_s"]) and ph["duration_s"] > 0:
            ax.axvspan(ph["start_s"] * scale, (ph["start_s"] + ph["duration_s"]) * scale,
                       color=PHASE_COLOURS.get(ph["name"], "#eeeeee"), lw=0)


def _plain(ax) -> None:
    """Tick labels as numbers, never an offset (a hub rate held at 0.05 rad/s read
    as `1e-6+4.999e-2`)."""
    ax.ticklabel_format(axis="y", useOffset=False, style="plain")
    ax.grid(alpha=0.3)


def _scales(series: dict) -> dict:
    big = lambda key, at: float(np.nanmax(np.abs(series[key]))) > at  # noqa: E731
    return {"length": (1e-3, "km") if big("length", 2000.0) else (1.0, "m"),
            "tension": (1e-3, "kN") if big("tension", 2000.0) else (1.0, "N"),
            "torque": (1e-3, "kN m") if big("torque", 2000.0) else (1.0, "N m"),
            "power": (1e-3, "kW") if big("power", 2000.0) else (1.0, "W"),
            "energy": (1e-6, "MJ") if big("input_energy", 2e6) else (1.0, "J")}


def _panels(series: dict, layout: str, unlimited_power: bool) -> list[dict]:
    """What each panel draws: a label and curves (series key, colour, legend, scale)."""
    sc = _scales(series)
    deg = (math.degrees(1.0), "deg")
    angle = {"label": "tether angle φ (deg)",
             "curves": [("phi", RUN, "run", deg[0])], "nominal": "phi"}
    length = {"label": f"tether length L ({sc['length'][1]})",
              "curves": [("length", RUN, "run", sc["length"][0])]}
    hub = {"label": "hub rate θ̇ (rad/s)", "curves": [("theta_dot", RUN, "run", 1.0)]}
    tension = {"label": f"tension ({sc['tension'][1]})",
               "curves": [("tension", RUN, "run", sc["tension"][0])], "limits": True,
               "nominal": "tension"}
    energy = {"label": f"energy ({sc['energy'][1]})", "curves": [
        ("kinetic_energy", RUN, "kinetic", sc["energy"][0]),
        ("input_energy", COMMANDED, "motor input ∫τθ̇dt", sc["energy"][0]),
        ("braking_energy", TRIP, "tether braking", sc["energy"][0])]}
    if layout == "paper":  # the paper's panels: Figs. 2 and 4 end in tension, 5 and 6 in energy
        last = tension if unlimited_power else {
            "label": f"kinetic energy ({sc['energy'][1]})",
            "curves": [("kinetic_energy", RUN, "run", sc["energy"][0])]}
        return [angle, length, hub, last]
    return [angle, length,
            {"label": "winch rate L̇ (m/s)", "curves": [("length_rate", RUN, "measured", 1.0)],
             "commanded": "winch_rate"},
            hub, tension,
            {"label": f"hub torque ({sc['torque'][1]})",
             "curves": [("torque", RUN, "measured", sc["torque"][0])], "commanded": "torque"},
            {"label": f"motor power ({sc['power'][1]})",
             "curves": [("power", RUN, "run", sc["power"][0])]},
            energy]


def _events(events) -> list[tuple[float, str, str]]:
    """(t, short label, colour) of the supervisor's events worth a line: holds,
    resumes, trips, resets, watchdogs, the plant lost and the mission's end."""
    marks = []
    for e in events:
        t, text = e.get("t_s"), e.get("event", "")
        if t is None or not math.isfinite(t) or text.startswith("measured phase") \
                or text.endswith("start-up"):
            continue
        word = next((w for w in EVENT_COLOURS if w in text.split(":")[0]), None)
        if word is None:
            continue
        marks.append((t, text.split(":")[0][:28], EVENT_COLOURS[word]))
    return marks


def plot_mission(series: dict, phases: list[dict], paths, title: str = "",
                 tension_limits: dict | None = None, reference: dict | None = None,
                 commands: dict | None = None, events=(), nominal: dict | None = None,
                 layout: str = "full", unlimited_power: bool = True) -> list[Path]:
    """The mission figure, written to each of `paths` (PNG, SVG, PDF by suffix).

    `layout` "full": tether angle, length, winch rate, hub rate, tension, torque,
    power and energy; "paper": the paper's four panels (angle, length, hub rate,
    and tension, or with limited power kinetic energy). Phases are shaded.
    `reference` (same keys, e.g. the offline prediction) is drawn dashed in grey,
    each panel with a residual below it (run - reference); `commands` (t,
    torque, winch_rate: what the controller commanded) over the measured ones;
    `events` (the supervisor's, t_s and event) as vertical lines; `nominal`
    (t, phi: the phase law's nominal tether angle; tension: the mission's
    nominal tension) dotted; `tension_limits` (name: N) dash-dotted."""
    t, tlabel = _time_axis(series["t"])
    scale = t[1] / series["t"][1] if len(t) > 1 and series["t"][1] else 1.0
    panels = _panels(series, layout, unlimited_power)
    cols = 2
    rows = math.ceil(len(panels) / cols)
    residual = reference is not None
    heights = [3, 1] * rows if residual else [1] * rows
    fig = plt.figure(figsize=(11, 2.4 * rows * (1.35 if residual else 1.0) + 0.6),
                     layout="constrained")
    grid = fig.add_gridspec(len(heights), cols, height_ratios=heights)
    marks = _events(events)
    first_axes = None
    bottoms = []
    for i, panel in enumerate(panels):
        r, c = divmod(i, cols)
        row = 2 * r if residual else r
        ax = fig.add_subplot(grid[row, c], sharex=first_axes)
        first_axes = first_axes or ax
        _shade(ax, phases, scale)
        _plain(ax)
        ax.set_ylabel(panel["label"], fontsize=9)
        if layout == "paper":
            ax.set_title(f"({'abcd'[i]})", loc="left", fontsize=9)
        for j, (key, colour, label, k) in enumerate(panel["curves"]):
            ax.plot(t, series[key] * k, color=colour, lw=1.3, label=label)
            if residual:
                ax.plot(reference["t"] * scale, reference[key] * k, "--", color=PREDICTION,
                        lw=1.0, label=None if j else "offline prediction")
        k0 = panel["curves"][0][3]
        if commands is not None and panel.get("commanded") in commands:
            ax.step(commands["t"] * scale, commands[panel["commanded"]] * k0, where="post",
                    color=COMMANDED, lw=0.9, alpha=0.8, label="commanded")
        nom = panel.get("nominal")
        if nominal and nom == "phi" and "phi" in nominal:
            ax.plot(nominal["t"] * scale, np.degrees(nominal["phi"]), ":", color=NOMINAL,
                    lw=1.0, label="nominal")
        elif nom == "phi" and "phi_nominal" in series:
            ax.plot(t, np.degrees(series["phi_nominal"]), ":", color=NOMINAL, lw=1.0,
                    label="nominal")
        if nominal and nom == "tension" and nominal.get("tension") is not None:
            ax.axhline(nominal["tension"] * k0, ls=":", color=NOMINAL, lw=1.0, label="nominal")
        if panel.get("limits"):
            for name, value in (tension_limits or {}).items():
                if value is not None and math.isfinite(value):
                    ax.axhline(value * k0, color=WARN if "warn" in name else TRIP, lw=1.0,
                               ls="-.", label=name)
        for tm, label, colour in marks:
            ax.axvline(tm * scale, color=colour, lw=0.8, alpha=0.8)
            if r == 0:
                ax.annotate(label, (tm * scale, 1.0), xycoords=("data", "axes fraction"),
                            rotation=90, va="top", ha="right", fontsize=6, color=colour)
        ax.legend(loc="best", fontsize=7)
        bottom = ax
        if residual:
            res = fig.add_subplot(grid[row + 1, c], sharex=first_axes)
            _shade(res, phases, scale)
            _plain(res)
            for key, colour, _, k in panel["curves"]:
                res.plot(t, (series[key] - np.interp(series["t"], reference["t"], reference[key]))
                         * k, color=colour, lw=0.9)
            res.axhline(0.0, color=PREDICTION, lw=0.8, ls="--")
            res.set_ylabel("run − pred.", fontsize=7)
            res.tick_params(labelsize=7)
            ax.tick_params(labelbottom=False)
            bottom = res
        bottoms.append((r, bottom))
        if r < rows - 1:
            bottom.tick_params(labelbottom=False)
    for r, ax in bottoms:
        if r == rows - 1:
            ax.set_xlabel(tlabel)
    handles = [matplotlib.patches.Patch(color=c, label=n) for n, c in PHASE_COLOURS.items()
               if any(p["name"] == n for p in phases)]
    fig.legend(handles=handles, loc="outside upper right", ncol=3, fontsize=8)
    fig.suptitle(title, x=0.02, ha="left", fontsize=10)
    return _save(fig, paths)


def plot_telemetry(t: np.ndarray, fields: dict[str, np.ndarray], phases: list[dict],
                   paths, title: str = "", events=()) -> list[Path]:
    """The supervisor's recorded /sling/telemetry (core.supervision.TELEMETRY) in six
    panels: tether angle against its nominal, tension filtered and nominal, motor
    power, tracking errors against the offline prediction, the energy ledger, and
    the state->command latency; phases shaded, events marked."""
    tt, tlabel = _time_axis(t)
    scale = tt[1] / t[1] if len(t) > 1 and t[1] else 1.0
    f = fields
    kn = np.nanmax(np.abs(f["tension_nominal_N"])) > 2000
    kw = np.nanmax(np.abs(f["power_W"])) > 2000
    mj = np.nanmax(np.abs(f["input_energy_J"])) > 2e6
    fig, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    marks = _events(events)
    for ax in axes.flat:
        _shade(ax, phases, scale)
        _plain(ax)
        for tm, _, colour in marks:
            ax.axvline(tm * scale, color=colour, lw=0.8, alpha=0.8)
    ax = axes[0, 0]
    ax.plot(tt, np.degrees(f["tether_angle_nominal_rad"] + f["tether_angle_error_rad"]),
            color=RUN, lw=1.2, label="measured")
    ax.plot(tt, np.degrees(f["tether_angle_nominal_rad"]), ":", color="k", lw=1.0,
            label="nominal")
    ax.set_ylabel("tether angle φ (deg)")
    ax = axes[0, 1]
    ts = 1e-3 if kn else 1.0
    ax.plot(tt, f["tension_filtered_N"] * ts, color="C0", lw=1.2, label="filtered")
    ax.plot(tt, f["tension_nominal_N"] * ts, ":", color="k", lw=1.0, label="nominal")
    ax.set_ylabel("tension (kN)" if kn else "tension (N)")
    ax = axes[1, 0]
    ax.plot(tt, f["power_W"] * (1e-3 if kw else 1.0), color="C0", lw=1.0)
    ax.set_ylabel("motor power (kW)" if kw else "motor power (W)")
    ax = axes[1, 1]
    ax.plot(tt, f["hub_rate_error_rad_s"], color="C0", lw=1.0, label="hub rate (rad/s)")
    twin = ax.twinx()
    twin.plot(tt, f["length_error_m"], color="C1", lw=1.0)
    twin.set_ylabel("length error (m, orange)")
    twin.ticklabel_format(axis="y", useOffset=False, style="plain")
    ax.set_ylabel("hub rate error (rad/s, blue)")
    ax = axes[2, 0]
    es = 1e-6 if mj else 1.0
    for key, colour, label in (("kinetic_energy_J", "C0", "kinetic"),
                               ("input_energy_J", "C2", "motor input"),
                               ("braking_energy_J", "C3", "tether braking")):
        ax.plot(tt, f[key] * es, color=colour, lw=1.2, label=label)
    ax.set_ylabel("energy (MJ)" if mj else "energy (J)")
    ax = axes[2, 1]
    ax.plot(tt, f["latency_s"] * 1e3, ".", color="C0", ms=1.5)
    ax.set_ylabel("state→command latency (ms)")
    for ax in (axes[0, 0], axes[0, 1], axes[2, 0]):
        ax.legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel(tlabel)
    fig.suptitle(title, x=0.02, ha="left", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, paths)


def _few_ticks(ax, x: bool = True) -> None:
    """Plain tick labels, few enough on x not to run into each other."""
    for axis in ("xy" if x else "y"):
        getattr(ax, f"{axis}axis").set_major_locator(MaxNLocator(5))
        ax.ticklabel_format(axis=axis, useOffset=False, style="plain")
    ax.grid(alpha=0.3)


def plot_study(rows: list[dict], varies, paths, title: str) -> list[Path]:
    """A study at a glance: histograms of the completed runs' peak tension (over the
    nominal) and mission time, and the peak tension against each varied key (failed
    runs as red crosses where they had a peak); a key held at one value has no panel."""
    done = [r for r in rows if r["completed"]]
    varies = [v for v in varies if not (v.sweep and len(v.args) == 1)]
    n = 2 + len(varies)
    cols = min(n, 3)
    fig, axes = plt.subplots(-(-n // cols), cols, figsize=(4.6 * cols, 3.6 * -(-n // cols)),
                             squeeze=False, layout="constrained")
    axes = axes.ravel()
    hours = bool(done) and max(r["mission_time_s"] for r in done) > 4 * 3600
    for ax, key, label, scale in ((axes[0], "peak_to_nominal", "peak tension / nominal", 1.0),
                                  (axes[1], "mission_time_s",
                                   "mission time (h)" if hours else "mission time (s)",
                                   1 / 3600 if hours else 1.0)):
        values = np.array([r[key] for r in done], float) * scale
        ax.hist(values[np.isfinite(values)], bins=min(40, max(5, len(done) // 5)), color=RUN)
        ax.set_xlabel(label)
        ax.set_ylabel("completed runs")
        _few_ticks(ax)
    for ax, v in zip(axes[2:], varies):
        for group, style in ((done, dict(color=RUN, marker="o", s=12, label="completed")),
                             ([r for r in rows if not r["completed"]
                               and math.isfinite(r["peak_to_nominal"])],
                              dict(color=TRIP, marker="x", s=24, label="failed"))):
            if group:
                ax.scatter([r[v.key] for r in group], [r["peak_to_nominal"] for r in group],
                           **style)
        unit = key_unit(v.key)
        ax.set_xlabel(f"{v.key} ({unit})" if unit else v.key)
        ax.set_ylabel("peak tension / nominal")
        _few_ticks(ax, x=key_kind(v.key) is not str)
        ax.legend(fontsize="small")
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(title)
    return _save(fig, paths)
