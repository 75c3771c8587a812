"""Studies (sling_ros.core.study): the --vary grammar, the seeded draws, one run's row
against the simulator's own summary, failures with their reasons, and the summary."""
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from sling_ros.core.config import read_yaml_file
from sling_ros.core.errors import ConfigError
from sling_ros.core.simulate import Disturbance, simulate
from sling_ros.core.summary import jsonable  # (NaN as None: comparable)
from sling_ros.core.study import (END_STATE, INVALID, METRICS, SLACK, WRAPPED, draw, execute,
                                  parse_vary, run_one, summarize_study)
from tests.conftest import CONFIG, mission

FIG2 = read_yaml_file(CONFIG / "paper_fig2.yaml", "mission file")
LAB = read_yaml_file(CONFIG / "lab_ideal.yaml", "mission file")


def test_vary_grammar():
    assert parse_vary("payload_mass=uniform:800,1.2e3").args == (800.0, 1200.0)
    assert parse_vary("beta=normal:0.5,0.1").kind == "normal"
    assert parse_vary("deploy_law=list:measured,damped").args == ("measured", "damped")
    assert parse_vary("command_delay=list:0,2").args == (0, 2)  # a whole-number key: listed
    assert parse_vary("plant.mass_error=uniform:-0.2,0.2").args == (-0.2, 0.2)
    assert parse_vary("plant.delay=list:0,2").args == (0, 2)


@pytest.mark.parametrize("text, names", [
    ("payload_mass", "expected KEY=DIST"),
    ("payload_mass=gauss:1,2", "expected KEY=DIST"),
    ("pay_load=uniform:1,2", "unknown key 'pay_load'"),
    ("payload_mass=uniform:2,1", "LOW 2 must be below HIGH 1"),
    ("payload_mass=uniform:1", "two finite numbers"),
    ("payload_mass=uniform:1,.inf", "two finite numbers"),
    ("payload_mass=normal:1000,0", "SD 0 must be > 0"),
    ("command_delay=uniform:0,3", "a whole-number key; draw it with list:"),
    ("deploy_law=list:measured,bangbang", "deploy_law = 'bangbang': must be one of"),
    ("scenario=normal:1,2", "a text key"),
    ("payload_mass=list:", "at least one value"),
    ("payload_mass=list:-5", "outside the allowed range"),
    ("plant.mass=uniform:0,1", "unknown key 'plant.mass'; known keys: scenario"),
    ("plant.delay=uniform:0,3", "plant.delay is a whole-number key; draw it with list:"),
    ("plant.delay=list:1.5", "plant.delay = 1.5: a whole number of periods"),
    ("plant.inertia_error=list:-1", "plant.inertia_error = -1: a fraction in (-1, .inf)"),
])
def test_a_bad_vary_names_what_is_wrong(text, names):
    with pytest.raises(ConfigError, match="--vary") as err:
        parse_vary(text)
    assert names in str(err.value)


def test_draws_depend_on_the_seed_only_and_lists_make_a_grid():
    varies = [parse_vary("payload_mass=uniform:800,1200"),
              parse_vary("deploy_law=list:measured,damped"), parse_vary("beta=list:0.3,0.6")]
    runs = draw(varies, 3, seed=7)
    assert runs == draw(varies, 3, seed=7) and runs != draw(varies, 3, seed=8)
    assert len(runs) == 2 * 2 * 3
    grid = [(r["deploy_law"], r["beta"]) for r in runs]
    assert grid == [(law, b) for law in ("measured", "damped") for b in (0.3, 0.6)
                    for _ in range(3)]  # each point `runs` times, in the order given
    masses = [r["payload_mass"] for r in runs]
    assert len(set(masses)) == len(masses) and all(800 <= m <= 1200 for m in masses)
    assert masses == list(np.random.default_rng(7).uniform(800, 1200, len(runs)))
    with pytest.raises(ConfigError, match="given twice"):
        draw([varies[0], varies[0]], 2, 0)
    with pytest.raises(ConfigError, match="--runs 0"):
        draw(varies, 0, 0)


def test_a_run_row_is_the_simulators_summary():
    row = run_one(FIG2, {"payload_mass": 900.0}, extend=100.0)
    sm = simulate(mission("paper_fig2", payload_mass=900.0), extend=100.0).summary
    assert row["completed"] and row["failure"] is None and row["reason"] is None
    for key in METRICS:
        expected = (sm["peak_tension_N"] / sm["nominal_tension_N"] if key == "peak_to_nominal"
                    else sm[key])
        assert row[key] == expected, key


def test_a_plant_key_runs_the_controller_against_a_plant_it_does_not_know():
    """`plant.` keys are the simulator's Disturbance, not the mission: the controller
    plans for the mission's sling while the plant is heavier and its commands late."""
    keys = {"plant.mass_error": 0.15, "plant.inertia_error": -0.3, "plant.delay": 2}
    row = run_one(FIG2, keys, extend=100.0)
    sm = simulate(mission("paper_fig2"), extend=100.0, disturbance=Disturbance(
        mass_error=0.15, inertia_error=-0.3, delay=2)).summary
    assert not row["completed"] and row["failure"] == WRAPPED  # the 90° law, perturbed
    assert row["reason"] == sm["slack"]["reason"] and "wrapping on the hub" in row["reason"]
    assert (row["peak_tension_N"], row["final_hub_rate_rad_s"]) == (
        sm["peak_tension_N"], sm["final_hub_rate_rad_s"])
    assert row["peak_tension_N"] != run_one(FIG2, {}, extend=100.0)["peak_tension_N"]
    invalid = run_one(FIG2, {"plant.mass_error": -1.5})
    assert invalid["failure"] == INVALID and invalid["reason"].startswith("plant.mass_error = -1.5")


def test_a_run_off_its_end_state_is_its_own_failure():
    """Scenario D at 5 kW from 0.03 rad/s on the measured law ends 42 % short of final_rate
    (tests/unit/test_docked.py): the row says so, apart from a run out of time."""
    row = run_one(read_yaml_file(CONFIG / "paper_fig5.yaml", "mission file"),
                  {"scenario": "D", "deploy_start_rate": 0.03})
    assert row["failure"] == END_STATE and not row["completed"]
    assert row["reason"].startswith("the end state missed: hub rate 0.0287")


def test_failures_keep_their_reasons():
    invalid = run_one(FIG2, {"payload_mass": -3.0})
    assert invalid["failure"] == INVALID and "payload_mass = -3" in invalid["reason"]
    assert all(math.isnan(invalid[k]) for k in METRICS)
    slack = run_one(LAB, {"winch_accel_limit": 1.0})  # the reel outruns the line's tension
    assert slack["failure"] == SLACK and not slack["completed"]
    assert "slack tether" in slack["reason"] and math.isfinite(slack["peak_tension_N"])


def test_a_pool_gives_the_rows_a_single_process_gives():
    varies = [parse_vary("payload_mass=normal:1000,700")]  # some draws are negative: invalid
    runs = draw(varies, 8, seed=2)
    with ProcessPoolExecutor(2) as pool:
        rows = dict(execute(FIG2, runs, pool))
    assert sorted(rows) == list(range(len(runs)))
    for i, overrides in enumerate(runs):
        assert jsonable(rows[i]) == jsonable({"run": i, **overrides, **run_one(FIG2, overrides)})
    invalid = [i for i, r in enumerate(runs) if r["payload_mass"] <= 0]
    assert invalid and [i for i in rows if rows[i]["failure"] == INVALID] == invalid


def test_summary_percentiles_and_failures():
    varies = [parse_vary("payload_mass=normal:1000,700")]
    runs = draw(varies, 8, seed=2)
    rows = [{"run": i, **r, **run_one(FIG2, r)} for i, r in enumerate(runs)]
    s = summarize_study(rows, varies, seed=2, planned=len(runs))
    done = [r for r in rows if r["completed"]]
    assert s["runs"] == len(runs) and s["completed"] == len(done) < len(runs)
    peaks = [r["peak_tension_N"] for r in done]
    assert s["metrics"]["peak_tension_N"]["p95"] == np.percentile(peaks, 95)
    assert s["metrics"]["peak_tension_N"]["max"] == max(peaks)
    first = min(r["run"] for r in rows if not r["completed"])
    assert s["failures"][INVALID] == {"runs": len(runs) - len(done), "first_run": first,
                                      "example": rows[first]["reason"]}
