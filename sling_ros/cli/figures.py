"""Paper-style mission figures (matplotlib, no display needed)."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..core.vocabulary import DEPLOYMENT, FINAL_SPIN, INITIAL_SPIN  # noqa: E402

PHASE_COLOURS = {INITIAL_SPIN: "#f2e6d9", DEPLOYMENT: "#dcebf7", FINAL_SPIN: "#e3f2dc"}


def _time_axis(t: np.ndarray) -> tuple[np.ndarray, str]:
    span = float(t[-1] - t[0]) if len(t) else 0.0
    return (t / 3600.0, "time (h)") if span > 4 * 3600 else (t, "time (s)")


def plot_mission(series: dict, phases: list[dict], path: str | Path, title: str = "",
                 tension_limits: dict | None = None, reference: dict | None = None) -> Path:
    """Write the six-panel figure: tether angle, length, deployment rate, hub rate,
    tension (with any supervisor limits), energy and motor power; phases shaded.

    `reference` is an optional second series (same keys) drawn dashed, e.g. the
    offline prediction next to a recorded run.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t, tlabel = _time_axis(series["t"])
    scale = t[1] / series["t"][1] if len(t) > 1 and series["t"][1] else 1.0
    fig, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    km = float(np.max(series["length"])) > 2000.0
    panels = [
        ("tether angle φ (deg)", lambda s: np.degrees(s["phi"]), "phi_nominal"),
        ("tether length L (km)" if km else "tether length L (m)",
         lambda s: s["length"] / (1000.0 if km else 1.0), None),
        ("deployment rate L̇ (m/s)", lambda s: s["length_rate"], None),
        ("hub rate θ̇ (rad/s)", lambda s: s["theta_dot"], None),
        ("tension (kN)" if np.max(series["tension"]) > 2000 else "tension (N)", None, None),
        ("energy (MJ)" if np.max(series["input_energy"]) > 2e6 else "energy (J)", None, None),
    ]
    ten_scale = 1e-3 if np.max(series["tension"]) > 2000 else 1.0
    e_scale = 1e-6 if np.max(series["input_energy"]) > 2e6 else 1.0
    for ax, (label, fn, nominal) in zip(axes.flat, panels):
        for ph in phases:
            if math.isfinite(ph["duration_s"]) and ph["duration_s"] > 0:
                ax.axvspan(ph["start_s"] * scale, (ph["start_s"] + ph["duration_s"]) * scale,
                           color=PHASE_COLOURS.get(ph["name"], "#eeeeee"), lw=0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if fn is not None:
            ax.plot(t, fn(series), color="C0", lw=1.2, label="run")
            if reference is not None:
                rt = reference["t"] * scale
                ax.plot(rt, fn(reference), "--", color="C3", lw=1.0, label="offline prediction")
            if nominal and nominal in series:
                ax.plot(t, np.degrees(series[nominal]), ":", color="k", lw=1.0, label="nominal")
            if (nominal and nominal in series) or reference is not None:
                ax.legend(loc="best", fontsize=8)
    ax = axes[2, 0]
    ax.plot(t, series["tension"] * ten_scale, color="C0", lw=1.2, label="tension")
    if reference is not None:
        ax.plot(reference["t"] * scale, reference["tension"] * ten_scale, "--", color="C3",
                lw=1.0, label="offline prediction")
    for name, value in (tension_limits or {}).items():
        if value is not None and math.isfinite(value):
            ax.axhline(value * ten_scale, color="C1" if "warn" in name else "C3", lw=1.0,
                       ls="-.", label=name)
    ax.legend(loc="best", fontsize=8)
    ax = axes[2, 1]
    for key, colour, label in (("kinetic_energy", "C0", "kinetic"),
                               ("input_energy", "C2", "motor input ∫τθ̇dt"),
                               ("braking_energy", "C3", "tether braking ∫T L̇ dt")):
        ax.plot(t, series[key] * e_scale, color=colour, lw=1.2, label=label)
    ax.legend(loc="upper left", fontsize=8)
    if "power" in series:  # motor power on its own axis
        twin = ax.twinx()
        p_scale, p_unit = (1e-3, "kW") if np.max(np.abs(series["power"])) > 2e3 else (1.0, "W")
        twin.plot(t, series["power"] * p_scale, color="C7", lw=0.8, alpha=0.7)
        twin.set_ylabel(f"motor power ({p_unit}, grey)")
    for ax in axes[-1]:
        ax.set_xlabel(tlabel)
    handles = [matplotlib.patches.Patch(color=c, label=n) for n, c in PHASE_COLOURS.items()
               if any(p["name"] == n for p in phases)]
    fig.legend(handles=handles, loc="upper right", ncol=3, fontsize=8)
    fig.suptitle(title, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_telemetry(t: np.ndarray, fields: dict[str, np.ndarray], phases: list[dict],
                   path: str | Path, title: str = "") -> Path:
    """The supervisor's recorded /sling/telemetry (core.supervision.TELEMETRY) in six
    panels: tether angle against its nominal, tension filtered and nominal, motor
    power, tracking errors against the offline prediction, the energy ledger, and
    the state->command latency; phases shaded."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tt, tlabel = _time_axis(t)
    scale = tt[1] / t[1] if len(t) > 1 and t[1] else 1.0
    f = fields
    kn = np.nanmax(np.abs(f["tension_nominal_N"])) > 2000
    kw = np.nanmax(np.abs(f["power_W"])) > 2000
    mj = np.nanmax(np.abs(f["input_energy_J"])) > 2e6
    fig, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    for ax in axes.flat:
        for ph in phases:
            if math.isfinite(ph["duration_s"]) and ph["duration_s"] > 0:
                ax.axvspan(ph["start_s"] * scale, (ph["start_s"] + ph["duration_s"]) * scale,
                           color=PHASE_COLOURS.get(ph["name"], "#eeeeee"), lw=0)
        ax.grid(alpha=0.3)
    ax = axes[0, 0]
    ax.plot(tt, np.degrees(f["tether_angle_nominal_rad"] + f["tether_angle_error_rad"]),
            color="C0", lw=1.2, label="measured")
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
    fig.suptitle(title, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
