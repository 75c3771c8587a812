"""Mission configuration: the one schema shared by the CLI, the offline simulators
and (through parameter descriptors) the ROS nodes.

Every value is SI, angles in radians. `load_mission` / `mission_from_dict` check
everything before anything runs and raise `ConfigError` naming the key, the value
and the allowed range.
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from .dynamics import hub_swing_frequency
from .errors import ConfigError
from .schema import INF, REQUIRED, Param, fmt
from .vocabulary import (CONTROL_I_SCENARIOS, DEPLOY_DAMPED, DEPLOY_LAWS, DEPLOY_MEASURED,
                         SCENARIOS, SPIN_DOCKED, SPIN_UPS)

CONTROL_PERIOD_MIN = 1e-5  # s (100 kHz): below it a mission is not a control loop
MAX_STEPS = 1e8  # control periods a planned mission may take (about 20 min offline at 10 us)
FINITE = {"high_open": True}  # a quantity with no meaning at infinity: .inf is refused

# The schema, in the order a mission file lists it.
SCHEMA: tuple[Param, ...] = (
    Param("scenario", "", "mission profile of the paper's Table 1", kind=str, choices=SCENARIOS),
    Param("payload_mass", "kg", "point-mass payload at the tether tip", low=0.0, **FINITE),
    Param("hub_radius", "m", "hub rim radius r where the tether leaves the hub", low=0.0,
          **FINITE),
    Param("hub_inertia", "kg m^2", "hub moment of inertia about its axis", low=0.0, **FINITE),
    Param("final_length", "m", "tether length L_f at the end of deployment", low=0.0, **FINITE),
    Param("final_rate", "rad/s", "hub rate at the end of the mission", low=0.0, **FINITE),
    Param("control_period", "s", "period of the controller (and of the simulator's lockstep)",
          low=CONTROL_PERIOD_MIN, low_open=False, **FINITE),
    Param("power_limit", "W", "motor power limit P; .inf selects the unlimited-power laws",
          default=INF, low=0.0),
    Param("torque_limit", "N m", "hub motor torque limit; .inf is an ideal motor",
          default=INF, low=0.0),
    Param("spin_up", "", "a torque-limited spin-up from rest: docked, the retracted payload "
          "latched at the rim (a rigid body, released when the reel first pays out), or free "
          "on its initial_length of tether (which a hard spin-up swings over the hub)",
          default=SPIN_DOCKED, kind=str, choices=SPIN_UPS),
    Param("winch_rate_limit", "m/s", "winch reel-out rate limit", default=INF, low=0.0),
    Param("winch_accel_limit", "m/s^2",
          "winch acceleration limit; .inf is an ideal winch that steps to the commanded rate",
          default=INF, low=0.0),
    Param("command_delay", "periods", "control periods from a state to the moment the command "
          "answering it acts (a rig's latency, measured on it; the simulator, which applies "
          "each command at once, refuses any but 0); the controller commands the state it "
          "predicts for then", default=0, kind=int, low=0.0, low_open=False, high=100.0),
    Param("torque_observer_gain", "", "fraction of each period's hub surprise (the measured "
          "rate against the model's prediction, as torque) added to the estimate of the torque "
          "the model misses, a payload or hub other than the mission's; 0: off. Set "
          "command_delay with it: an unmodelled delay reads as a surprise", default=0.0,
          low=0.0, low_open=False, high=1.0),
    Param("deploy_start_rate", "rad/s",
          "hub rate at the start of deployment; null: final_rate", default=None, low=0.0,
          nullable=True, **FINITE),
    Param("deploy_end_rate", "rad/s",
          "hub rate at the end of deployment; null: final_rate for D, deploy_start_rate for A, B",
          default=None, low=0.0, nullable=True, **FINITE),
    Param("deploy_angle", "rad", "nominal tether angle during an unlimited-power deployment",
          default=math.pi / 2, low=0.0, high=math.pi / 2),
    Param("beta", "", "fraction of final_length at which the angle ramps to 0 (Eq. 30); "
          "0 keeps the angle constant", default=0.0, low=0.0, high=1.0, low_open=False,
          high_open=True),
    Param("final_spin_accel", "rad/s^2",
          "hub acceleration in an unlimited-power final spin; null: the Eq. 18 bound",
          default=None, low=0.0, nullable=True, **FINITE),
    Param("deploy_law", "", "deployment law at constrained power: on the measured state "
          "(measured: Eq. 7, for C and D Eq. 9, all power to the hub) or on the plan "
          "(scheduled: L(t) of Eq. 41; for C and D the hub on its planned rate within the power "
          "limit, the winch on Eq. 9 at Eq. 43's angle); damped: the tether angle's closed loop "
          "(unlimited power, scenarios A and B); at constrained power, A and B: the measured "
          "deployment, then a settling phase that ramps the hub's torque down to leave the "
          "tether at rest", default=DEPLOY_MEASURED, kind=str,
          choices=DEPLOY_LAWS),
    Param("damping_bandwidth", "rad/s", "damped law: the angle loop's natural frequency "
          "(critically damped); null: twice the tether's libration frequency at final_length, "
          "2 w sqrt(r / L_f)", default=None, low=0.0, nullable=True, **FINITE),
    Param("damping_tension_margin", "", "damped law: the angle ramp keeps the tension below "
          "(1 + margin) m w^2 (L_f + r)", default=0.04, low=0.0, high=1.0),
    Param("settling_swings", "", "damped law at constrained power: the settling ramp's "
          "shortest duration, in periods of the hub's swing against the tether; a shorter ramp "
          "leaves less power unused (half the ramp) and more libration", default=10.0,
          low=0.0, **FINITE),
    Param("initial_length", "m", "tether length at the start (L = 0 is a singularity of the "
          "tether-angle equation); null: 1e-4 final_length", default=None, low=0.0,
          nullable=True, **FINITE),
)
PARAMS: dict[str, Param] = {p.name: p for p in SCHEMA}


@dataclass(frozen=True)
class Mission:
    """A validated mission: schema keys with every derived (null) value resolved."""

    scenario: str
    payload_mass: float
    hub_radius: float
    hub_inertia: float
    final_length: float
    final_rate: float
    control_period: float
    power_limit: float
    torque_limit: float
    spin_up: str
    winch_rate_limit: float
    winch_accel_limit: float
    command_delay: int
    torque_observer_gain: float
    deploy_start_rate: float
    deploy_end_rate: float
    deploy_angle: float
    beta: float
    final_spin_accel: float
    deploy_law: str
    damping_bandwidth: float
    damping_tension_margin: float
    settling_swings: float
    initial_length: float

    @property
    def unlimited_power(self) -> bool:
        return math.isinf(self.power_limit)

    @property
    def constant_rate_deployment(self) -> bool:
        """Scenarios A and B deploy at a constant hub rate (Control I); C and D
        accelerate the hub while deploying (Control II)."""
        return self.scenario in CONTROL_I_SCENARIOS

    @property
    def settles(self) -> bool:
        """The damped law at constrained power ends with a final spin and a settling ramp of
        the hub's torque (core/damping.py, SettlingRamp), in scenario A too."""
        return self.deploy_law == DEPLOY_DAMPED and not self.unlimited_power

    @property
    def has_final_spin(self) -> bool:
        return self.deploy_end_rate < self.final_rate or self.settles

    def settling_time(self, rate: float) -> float:
        """The settling ramp's shortest duration (s) at hub rate `rate` (rad/s):
        settling_swings periods of the deployed hub's swing against the tether."""
        return self.settling_swings * 2.0 * math.pi / hub_swing_frequency(
            self.payload_mass, self.hub_radius, self.hub_inertia, self.final_length, rate)

    @property
    def libration_period(self) -> float:
        """The free tether's libration period (s) at the final state, 2 pi / (w_f sqrt(r / L_f))."""
        return 2.0 * math.pi / (self.final_rate * math.sqrt(self.hub_radius / self.final_length))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> "Mission":
        return mission_from_dict({**self.to_dict(), **changes})


def check_simulated(ms: Mission) -> None:
    """Refuse a mission the simulator cannot stand in for: it applies each command at
    once, so a declared command_delay (a rig's latency) has the controller lead a
    delay that is not there, and the Fig. 2 tether slackens at 49 s."""
    if ms.command_delay:
        raise ConfigError(f"command_delay = {ms.command_delay}: the simulator applies each "
                          "command at once; declare a rig's delay for its drives (--mode "
                          "drivers or hil); a study plays one with plant.delay")


def final_spin_accel_bound(r: float, length: float, rate: float) -> float:
    """Eq. 18: the largest constant hub acceleration for which Eq. 16 has a solution."""
    return (r / length) * rate**2 / math.sqrt(1.0 - (r / length) ** 2)


def mission_from_dict(values: Mapping[str, Any]) -> Mission:
    """Validate a mapping of schema keys and return the resolved Mission.

    Parameters
    ----------
    values : schema key -> value (SI units, angles in radians; null: derived).

    Returns
    -------
    Mission
        Every value checked, every derived (null) value resolved.

    Raises
    ------
    ConfigError
        Naming the key, the value and the allowed range.
    """
    if not isinstance(values, Mapping):
        raise ConfigError(f"a mission is a mapping of keys to values, not {type(values).__name__}")
    unknown = sorted(set(values) - set(PARAMS))
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(map(repr, unknown))}; "
                          f"known keys: {', '.join(PARAMS)}")
    v: dict[str, Any] = {}
    for p in SCHEMA:
        if p.name in values:
            v[p.name] = p.check(values[p.name])
        elif p.default is REQUIRED:
            raise ConfigError(f"missing key {p.name!r} ({p.description}; {p.range_text()} {p.unit})")
        else:
            v[p.name] = p.default
    _resolve_and_cross_check(v)
    return Mission(**v)


def _resolve_and_cross_check(v: dict[str, Any]) -> None:
    r, lf, wf, sc = v["hub_radius"], v["final_length"], v["final_rate"], v["scenario"]
    if lf <= r:
        raise ConfigError(f"final_length = {fmt(lf)}: must exceed hub_radius = {fmt(r)} m")
    if v["initial_length"] is None:
        v["initial_length"] = 1e-4 * lf
    if not v["initial_length"] < lf:
        raise ConfigError(f"initial_length = {fmt(v['initial_length'])}: must be in (0, "
                          f"final_length = {fmt(lf)}) m")

    ws = wf if v["deploy_start_rate"] is None else v["deploy_start_rate"]
    we = v["deploy_end_rate"]
    if we is None:
        if sc == "C":
            raise ConfigError("deploy_end_rate is required for scenario C "
                              f"(in (deploy_start_rate, final_rate) = ({fmt(ws)}, {fmt(wf)}) rad/s)")
        we = wf if sc == "D" else ws
    if ws > wf:
        raise ConfigError(f"deploy_start_rate = {fmt(ws)}: must not exceed final_rate = {fmt(wf)} rad/s")
    if we > wf:
        raise ConfigError(f"deploy_end_rate = {fmt(we)}: must not exceed final_rate = {fmt(wf)} rad/s")
    if we < ws:
        raise ConfigError(f"deploy_end_rate = {fmt(we)}: must not be below deploy_start_rate "
                          f"= {fmt(ws)} rad/s (deployment rates never decrease)")
    rule = {  # Table 1: what each scenario does with the hub rate
        "A": (ws == wf, "scenario A deploys at final_rate: deploy_start_rate must equal final_rate"),
        "B": (ws == we, "scenario B deploys at a constant rate: deploy_end_rate must equal deploy_start_rate"),
        "C": (ws < we < wf, "scenario C accelerates during deployment to below final_rate: need "
                            "deploy_start_rate < deploy_end_rate < final_rate"),
        "D": (ws < we == wf, "scenario D accelerates during deployment to final_rate: need "
                             "deploy_start_rate < deploy_end_rate = final_rate"),
    }[sc]
    if not rule[0]:
        raise ConfigError(f"deploy_start_rate = {fmt(ws)}, deploy_end_rate = {fmt(we)}, "
                          f"final_rate = {fmt(wf)}: {rule[1]}")
    v["deploy_start_rate"], v["deploy_end_rate"] = ws, we

    if v["beta"] > 0 and (sc not in CONTROL_I_SCENARIOS or not math.isinf(v["power_limit"])):
        raise ConfigError(f"beta = {fmt(v['beta'])}: the modified angle profile (Eq. 30) applies to "
                          "unlimited-power scenarios A and B only; allowed range there [0, 1), "
                          "here 0")

    if v["deploy_law"] == DEPLOY_DAMPED:
        if sc not in CONTROL_I_SCENARIOS:
            raise ConfigError(f"deploy_law = {DEPLOY_DAMPED}: implemented for the constant-rate "
                              f"deployments, scenarios A and B; here scenario {sc}")
        if v["beta"] > 0:
            raise ConfigError(f"beta = {fmt(v['beta'])}: deploy_law = {DEPLOY_DAMPED} shapes its "
                              "own angle ramp; beta must be 0")
    if v["damping_bandwidth"] is None:
        v["damping_bandwidth"] = 2.0 * ws * math.sqrt(r / lf)

    # A held hub torque must still speed the hub up by the end of its period: beyond
    # half a swing of the hub against the tether the response reverses sign.
    limit = math.pi / hub_swing_frequency(v["payload_mass"], r, v["hub_inertia"], lf, wf)
    if v["control_period"] >= limit:
        raise ConfigError(f"control_period = {fmt(v['control_period'])}: must be below half the "
                          f"period of the hub's swing against the tether at the final state, "
                          f"(0, {limit:.4g}) s")

    bound = final_spin_accel_bound(r, lf, we)
    if v["final_spin_accel"] is None:
        v["final_spin_accel"] = bound
    elif v["final_spin_accel"] > bound * (1 + 1e-12):
        raise ConfigError(f"final_spin_accel = {fmt(v['final_spin_accel'])}: beyond the Eq. 18 bound; "
                          f"allowed range (0, {bound:.6g}] rad/s^2")


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads 1e3 and 2.5e8 as floats (YAML 1.2), not as strings (YAML 1.1)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                 |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                 |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                 |[-+]?\.(?:inf|Inf|INF)
                 |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def read_yaml(text: str):
    """Parse YAML with the mission loader."""
    return yaml.load(text, Loader=_Loader)


def read_yaml_file(path: str | Path, what: str) -> dict:
    """The mapping a YAML file holds (an empty file: {}); ConfigError names the file
    (`what`: "mission file", "rig file") and what is wrong with it."""
    path = Path(path)
    try:
        data = read_yaml(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{what} {str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} {str(path)!r} is a directory, not a YAML file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {str(path)!r} is not UTF-8 text (a binary file?)") from None
    except OSError as exc:
        raise ConfigError(f"{what} {str(path)!r} cannot be read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        reason = " ".join(str(exc).split())  # one line
        raise ConfigError(f"{what} {str(path)!r} is not valid YAML: {reason}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {str(path)!r} must hold a mapping of keys, "
                          f"not {type(data).__name__}")
    return data


def load_mission(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Mission:
    """Read a mission YAML file, apply `overrides` (already parsed values), validate.

    Raises
    ------
    ConfigError
        A missing or unreadable file, or a bad value (naming the file and the key).
    """
    data = read_yaml_file(path, "mission file")
    try:
        return mission_from_dict({**data, **(overrides or {})})
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one `key=value` override; the value is read as YAML (so .inf, 1e3, null work)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected key=value")
    if key not in PARAMS:
        raise ConfigError(f"--set {text!r}: unknown key {key!r}; known keys: {', '.join(PARAMS)}")
    try:
        value = read_yaml(raw)
    except yaml.YAMLError:
        raise ConfigError(f"--set {text!r}: value {raw!r} is not a YAML scalar") from None
    return key, value
