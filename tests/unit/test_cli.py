"""`sling plan` and `sling simulate` as a user runs them: the installed console script."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sling_ros.cli.main import build_parser
from tests.conftest import CONFIG, ROOT

SLING = str(Path(sys.executable).parent / "sling")
SIMULATE_KEYS = {"scenario", "control_period_s", "mission_time_s", "phases", "peak_tension_N",
                 "peak_tension_time_s", "nominal_tension_N", "final_kinetic_energy_J",
                 "input_energy_J", "tether_braking_energy_J"}


def sling(*args, check=True):
    out = subprocess.run([SLING, *args], capture_output=True, text=True, timeout=120)
    if check:
        assert out.returncode == 0, out.stderr
    return out


def test_plan_json():
    out = json.loads(sling("plan", "--config", str(CONFIG / "paper_fig6.yaml"), "--json").stdout)
    assert out["scenario"] == "B" and out["control_period_s"] == 5.0
    assert [p["name"] for p in out["phases"]] == ["initial_spin", "deployment", "final_spin"]
    assert out["mission_time_s"] == pytest.approx(sum(p["duration_s"] for p in out["phases"]))


def test_plan_table_and_overrides():
    out = sling("plan", "--config", str(CONFIG / "paper_fig4.yaml"), "--set", "beta=0.3").stdout
    assert "deployment" in out and "transition_time_s" in out and "480" in out  # 2 beta L_f/(r w)


def test_simulate_json_csv_and_plot(tmp_path):
    png, csv = tmp_path / "fig.png", tmp_path / "run.csv"
    out = sling("simulate", "--config", str(CONFIG / "paper_fig2.yaml"), "--json", "--extend",
                "1000", "--plot", str(png), "--csv", str(csv)).stdout
    summary = json.loads(out)
    assert SIMULATE_KEYS <= summary.keys()
    assert summary["mission_time_s"] == pytest.approx(1600.0)
    assert summary["run_end_s"] == pytest.approx(2600.0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("t_s,theta_rad,theta_dot_rad_s,") and len(lines) == 2602
    assert lines[0].endswith(",tension_N,torque_N_m,power_W,kinetic_energy_J,input_energy_J,"
                             "braking_energy_J,phi_nominal_rad,phase")
    assert lines[-1].endswith(",complete")


def test_simulate_table():
    out = sling("simulate", "--config", str(CONFIG / "lab_ideal.yaml")).stdout
    for word in ("initial_spin", "deployment", "final_spin", "peak tension", "mission time"):
        assert word in out


def test_simulate_continuous():
    out = json.loads(sling("simulate", "--config", str(CONFIG / "paper_fig4.yaml"),
                           "--continuous", "--json").stdout)
    assert out["method"] == "continuous"
    assert out["solver_evaluations"] > 1000 and "steps" not in out  # not "0 steps"
    # Eq. 33: 1965.3 s from L = 0; the run starts from L0 = 1 m, 0.08 s ahead
    assert out["mission_time_s"] == pytest.approx(1965.3 - 0.08, abs=0.05)


@pytest.mark.parametrize("args,words", [
    (["--set", "beta=1.5"], ["beta = 1.5", "[0, 1)"]),
    (["--set", "nonsense=1"], ["unknown key 'nonsense'"]),
    (["--set", "payload_mass"], ["expected key=value"]),
    (["--set", "payload_mass=.nan"], ["payload_mass = nan"]),
    (["--extend", "-5"], ["--extend -5.0"]),
])
def test_bad_input_fails_with_a_clear_message(args, words):
    out = sling("simulate", "--config", str(CONFIG / "paper_fig4.yaml"), *args, check=False)
    assert out.returncode == 2 and out.stdout == ""
    for w in words:
        assert w in out.stderr, out.stderr


def test_missing_config_file(tmp_path):
    out = sling("plan", "--config", str(tmp_path / "none.yaml"), check=False)
    assert out.returncode == 2 and "does not exist" in out.stderr


@pytest.mark.parametrize("path", sorted((CONFIG / "ros").glob("*.params.yaml")), ids=lambda p: p.stem)
def test_shipped_ros_params_files_are_the_missions(path):
    mission = CONFIG / path.name.replace(".params.yaml", ".yaml")
    generated = sling("params", "--config", str(mission)).stdout
    shipped = "".join(l for l in path.read_text().splitlines(True) if not l.startswith("#"))
    assert shipped == generated


@pytest.mark.parametrize("option,words", [
    (["--real-time-factor", "0"], "--real-time-factor: real_time_factor = 0"),
    (["--real-time-factor", "inf"], "--real-time-factor: real_time_factor = .inf"),
    (["--tension-trip", "-5"], "--tension-trip: tension_trip = -5"),
    (["--tension-filter-time", "-1"], "--tension-filter-time"),
    (["--timeout", "nan"], "--timeout nan: must be a finite number of seconds > 0"),
    (["--startup-timeout", "inf"], "--startup-timeout inf"),
    (["--domain", "-1"], "--domain -1: a ROS_DOMAIN_ID is a whole number in [0, 101]"),
    (["--domain", "102"], "--domain 102"),
    (["--set", "command_delay=2"], "command_delay = 2: the simulator applies each command at once"),
])
def test_run_options_are_refused_before_any_node_starts(tmp_path, option, words):
    out = sling("run", "--config", str(CONFIG / "lab_ideal.yaml"), "--runs-dir",
                str(tmp_path / "runs"), "--json", *option, check=False)
    assert out.returncode == 2
    assert words in out.stderr and json.loads(out.stdout) == {"error": out.stderr.split(
        "error: ", 1)[1].strip()}
    assert not (tmp_path / "runs").exists()  # nothing was started or recorded


def test_version_is_the_package_version():
    shipped = re.search(r"<version>(.+?)</version>", (ROOT / "package.xml").read_text()).group(1)
    assert sling("--version").stdout.strip() == f"sling {shipped}"


def test_every_option_has_help_and_shows_its_default():
    parser = build_parser()
    commands = next(a for a in parser._actions if a.choices and "run" in a.choices).choices
    for name, command in commands.items():
        for action in command._actions:
            assert action.help, f"sling {name} {action.option_strings or action.dest}: no help"
    text = sling("run", "--help").stdout
    assert "wall-clock limit of the mission (default: 3600.0)" in " ".join(text.split())
    assert "exit codes" in text and "4  degraded" in text
    assert "(default: None)" not in text  # derived defaults say how
    assert "exit codes" in sling("simulate", "--help").stdout


def test_params_does_not_take_json_it_would_ignore():
    out = sling("params", "--config", str(CONFIG / "lab_ideal.yaml"), "--json", check=False)
    assert out.returncode == 2 and "unrecognized arguments: --json" in out.stderr


@pytest.mark.parametrize("option,words", [
    (["--plot", "{tmp}/fig.xyz"], "--plot {tmp}/fig.xyz: must end in one of "),
    (["--csv", "{tmp}/out.txt"], "--csv {tmp}/out.txt: must end in one of .csv"),
    (["--csv", "{tmp}"], "is a directory"),
    (["--plot", "{tmp}/a_file/fig.png"], "{tmp}/a_file is not a directory this user can write"),
])
def test_output_options_are_refused_before_any_work(tmp_path, option, words):
    (tmp_path / "a_file").write_text("")
    option = [o.format(tmp=tmp_path) for o in option]
    out = sling("simulate", "--config", str(CONFIG / "paper_fig5.yaml"), "--json", *option,
                check=False)
    assert out.returncode == 2 and words.format(tmp=tmp_path) in out.stderr, out.stderr
    assert "error" in json.loads(out.stdout) and sorted(tmp_path.iterdir()) == [tmp_path / "a_file"]


def test_report_without_a_run_names_where_it_looked(tmp_path):
    out = sling("report", "--runs-dir", str(tmp_path), check=False)
    assert out.returncode == 2 and f"no run directory in {tmp_path}/" in out.stderr


def test_reported_times_carry_no_float_noise():
    """Phase times on the nanosecond grid: no -2.7e-10 s start, no 210000.00000000006 s."""
    plan = json.loads(sling("plan", "--config", str(CONFIG / "paper_fig5.yaml"), "--json").stdout)
    run = json.loads(sling("simulate", "--config", str(CONFIG / "lab_ideal.yaml"),
                           "--json").stdout)
    assert plan["mission_time_s"] == 210125.0
    for out in (plan, run):
        times = [out["mission_time_s"], *(p[k] for p in out["phases"] for k in ("start_s", "duration_s"))]
        assert all(t == round(t, 9) and t >= 0 for t in times if t is not None), times


def test_simulate_refuses_a_delay_declared_for_a_rig():
    """The offline simulator applies each command at once, as the simulator node does."""
    out = sling("simulate", "--config", str(CONFIG / "paper_fig2.yaml"), "--set", "command_delay=2",
                check=False)
    assert out.returncode == 2 and "command_delay = 2: the simulator applies" in out.stderr
