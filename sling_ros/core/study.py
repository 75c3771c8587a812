"""Studies: a Monte Carlo or a sweep of offline runs over any mission keys, and over
the plant the controller does not know (`plant.` + a `Disturbance` field: a payload
mass or hub inertia off the mission's, commands late).

Every run's keys are drawn here, in the calling process, from one seeded
generator and in run order, so a study's table depends on its seed and never on
how many workers ran it or in what order they finished. Each run is validated
like a mission file and simulated with the closed-loop core (`simulate`); a run
that is invalid, infeasible, slack, wrapped or not complete is a failure with its reason,
not the study's end. The runs go to any `concurrent.futures.Executor` (a process
pool, a Dask cluster's executor).
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import typing
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping

import numpy as np
import yaml

from .config import PARAMS, mission_from_dict, read_yaml
from .errors import ConfigError, InfeasibleError, SlingError
from .simulate import Disturbance, simulate

DISTRIBUTIONS = {"uniform": "uniform:LOW,HIGH", "normal": "normal:MEAN,SD",
                 "list": "list:A,B,C (a sweep: every value, with every other list's)"}
# a run's outcome, beside its varied keys; metrics of a run that failed are kept where
# it reached them (a slack run's peak tension until it went slack)
METRICS = ("mission_time_s", "peak_tension_N", "nominal_tension_N", "peak_to_nominal",
           "input_energy_J", "tether_braking_energy_J", "final_kinetic_energy_J",
           "final_hub_rate_rad_s", "final_length_m")
OUTCOME = ("completed", "failure", "reason")
PERCENTILES = (5, 50, 95)
PLANT = "plant."  # a varied key's prefix for the plant the controller does not know
PLANT_FIELDS = {f"{PLANT}{f.name}": f for f in dataclasses.fields(Disturbance)}
# what a failed run is, by the first matching cause
INVALID, INFEASIBLE, SLACK, WRAPPED, END_STATE, INCOMPLETE, ERROR = (
    "invalid", "infeasible", "slack", "wrapped", "end state missed", "not complete", "error")


@dataclass(frozen=True)
class Vary:
    """One varied mission key and its distribution."""

    key: str
    kind: str  # uniform, normal or list
    args: tuple  # (low, high), (mean, sd) or the list's values, checked by the key

    @property
    def sweep(self) -> bool:
        return self.kind == "list"

    def text(self) -> str:
        return f"{self.key}={self.kind}:{','.join(map(str, self.args))}"


def parse_vary(text: str) -> Vary:
    """`KEY=uniform:a,b`, `KEY=normal:mean,sd` or `KEY=list:a,b,c` (values read as YAML).

    Raises ConfigError naming the option, the key and what is wrong.
    """
    key, sep, dist = text.partition("=")
    key, (kind, colon, raw) = key.strip(), dist.partition(":")
    where = f"--vary {text!r}"
    if not sep or not key or not colon or kind not in DISTRIBUTIONS:
        raise ConfigError(f"{where}: expected KEY=DIST, DIST one of "
                          f"{'; '.join(DISTRIBUTIONS.values())}")
    if key not in PARAMS and key not in PLANT_FIELDS:
        raise ConfigError(f"{where}: unknown key {key!r}; known keys: "
                          f"{', '.join([*PARAMS, *PLANT_FIELDS])}")
    try:
        values = [read_yaml(v) for v in raw.split(",")] if raw.strip() else []
    except yaml.YAMLError:
        raise ConfigError(f"{where}: {raw!r} is not a comma-separated list of values") from None
    if kind == "list":
        if not values:
            raise ConfigError(f"{where}: a list needs at least one value")
        try:
            return Vary(key, kind, tuple(check_value(key, v) for v in values))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    if key_kind(key) is not float:
        what = "whole-number" if key_kind(key) is int else "text"
        raise ConfigError(f"{where}: {key} is a {what} key; draw it with list:A,B,C")
    if len(values) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                   and math.isfinite(v) for v in values):
        raise ConfigError(f"{where}: expected {DISTRIBUTIONS[kind]} with two finite numbers")
    a, b = map(float, values)
    if kind == "uniform" and not a < b:
        raise ConfigError(f"{where}: LOW {a:g} must be below HIGH {b:g}")
    if kind == "normal" and not b > 0:
        raise ConfigError(f"{where}: SD {b:g} must be > 0")
    return Vary(key, kind, (a, b))


def key_kind(key: str) -> type:
    """A varied key's type: float, int or str."""
    if key in PLANT_FIELDS:
        return typing.get_type_hints(Disturbance)[PLANT_FIELDS[key].name]
    return PARAMS[key].kind


def key_unit(key: str) -> str:
    return PLANT_FIELDS[key].metadata["unit"] if key in PLANT_FIELDS else PARAMS[key].unit


def check_value(key: str, value: Any) -> Any:
    """`value` as `key` takes it; ConfigError naming the key if it does not."""
    if key not in PLANT_FIELDS:
        return PARAMS[key].check(value)
    return getattr(disturbance({key: value}), key[len(PLANT):])


def disturbance(overrides: Mapping[str, Any]) -> Disturbance:
    """The plant of a run's `plant.` keys; ConfigError naming the key if one is wrong."""
    fields = {k[len(PLANT):]: v for k, v in overrides.items() if k in PLANT_FIELDS}
    try:
        return Disturbance(**fields)
    except SlingError as exc:
        raise ConfigError(f"{PLANT}{exc}") from None


def draw(varies: list[Vary], runs: int, seed: int) -> list[dict[str, Any]]:
    """Every run's varied keys, in run order: the sweep's grid (the lists' product, in
    the order given), each point `runs` times, with the random keys drawn afresh for
    every run from `numpy.random.default_rng(seed)`, key by key."""
    keys = [v.key for v in varies]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"--vary: a key is given twice ({', '.join(keys)})")
    if runs < 1:
        raise ConfigError(f"--runs {runs}: must be at least 1")
    sweeps = [v for v in varies if v.sweep]
    grid = [dict(zip((v.key for v in sweeps), point))
            for point in itertools.product(*(v.args for v in sweeps))]
    total = len(grid) * runs
    rng = np.random.default_rng(seed)
    drawn = {}
    for v in varies:
        if v.kind == "uniform":
            drawn[v.key] = rng.uniform(*v.args, total)
        elif v.kind == "normal":
            drawn[v.key] = rng.normal(*v.args, total)
    return [{k: (grid[i // runs][k] if k in grid[i // runs] else float(drawn[k][i]))
             for k in keys} for i in range(total)]


def failed(kind: str, reason: str) -> dict:
    return {"completed": False, "failure": kind, "reason": reason,
            **dict.fromkeys(METRICS, math.nan)}


def check_run(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict | None:
    """None if the run's mission is valid, else its failed row (why, naming the key)."""
    try:
        mission_from_dict({**base, **_mission_keys(overrides)})
        disturbance(overrides)
    except ConfigError as exc:
        return failed(INVALID, str(exc))
    return None


def _mission_keys(overrides: Mapping[str, Any]) -> dict:
    return {k: v for k, v in overrides.items() if k not in PLANT_FIELDS}


def run_one(base: Mapping[str, Any], overrides: Mapping[str, Any], extend: float = 0.0) -> dict:
    """One run's outcome and metrics (`OUTCOME` + `METRICS`); never raises for a run
    that fails, whatever the cause: the cause is its row's reason."""
    invalid = check_run(base, overrides)
    if invalid:
        return invalid
    try:
        sm = simulate(mission_from_dict({**base, **_mission_keys(overrides)}), extend=extend,
                      disturbance=disturbance(overrides)).summary
    except InfeasibleError as exc:
        return failed(INFEASIBLE, str(exc))
    except SlingError as exc:
        return failed(ERROR, str(exc))
    except Exception as exc:  # noqa: BLE001  a defect: one run's, reported with its type
        return failed(ERROR, f"{type(exc).__name__}: {exc}")
    row = {k: sm[k] for k in METRICS if k in sm}
    row["peak_to_nominal"] = sm["peak_tension_N"] / sm["nominal_tension_N"]
    kind, reason = failure(sm)
    return {"completed": kind is None, "failure": kind, "reason": reason, **row}


def failure(sm: Mapping[str, Any]) -> tuple[str | None, str | None]:
    """Why a simulated run (its summary) did not complete, as (cause, reason); (None,
    None) if it did."""
    if sm["slack"]:  # the taut-tether model's end: slack, or the tether on the hub
        return SLACK if sm["slack"]["angle_rad"] is None else WRAPPED, sm["slack"]["reason"]
    if sm["end_state_missed"]:
        return END_STATE, sm["end_state_missed"]
    if not sm["completed"]:
        return INCOMPLETE, (
            f"the schedule not at its end by t = {sm['run_end_s']:.6g} s (hub rate "
            f"{sm['final_hub_rate_rad_s']:.6g} rad/s, length {sm['final_length_m']:.6g} m)")
    return None, None


def execute(base: Mapping[str, Any], runs: list[dict], executor: Executor, extend: float = 0.0,
            done: Callable[[int, dict], None] | None = None) -> Iterator[tuple[int, dict]]:
    """Each run's (index, row) as it finishes: invalid runs at once, the others from
    `executor`. `done` is called with each."""
    futures = {}
    for i, overrides in enumerate(runs):
        invalid = check_run(base, overrides)
        if invalid:
            yield i, {"run": i, **overrides, **invalid}
        else:
            futures[executor.submit(run_one, dict(base), overrides, extend)] = i
    for future in as_completed(futures):
        i = futures[future]
        yield i, {"run": i, **runs[i], **future.result()}


def summarize_study(rows: list[dict], varies: list[Vary], seed: int, planned: int) -> dict:
    """The study's numbers: runs, completions, percentiles of the metrics over the
    completed runs, and the failures grouped by cause with an example reason each."""
    done = [r for r in rows if r["completed"]]
    stats = {}
    for key in METRICS:
        values = np.array([r[key] for r in done], float)
        values = values[np.isfinite(values)]
        stats[key] = ({f"p{p}": float(v) for p, v in zip(PERCENTILES,
                                                         np.percentile(values, PERCENTILES))}
                      | {"min": float(values.min()), "max": float(values.max()),
                         "mean": float(values.mean())}) if len(values) else None
    failures: dict[str, dict] = {}
    for r in sorted(rows, key=lambda r: r["run"]):
        if not r["completed"]:
            f = failures.setdefault(r["failure"], {"runs": 0, "first_run": r["run"],
                                                   "example": r["reason"]})
            f["runs"] += 1
    return {"planned_runs": planned, "runs": len(rows), "completed": len(done), "seed": seed,
            "vary": [v.text() for v in varies], "metrics": stats, "failures": failures}


def columns(varies: list[Vary]) -> list[str]:
    """The results table's columns, in order."""
    return ["run", *(v.key for v in varies), *OUTCOME, *METRICS]
