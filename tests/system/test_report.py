"""`sling report` and `sling replay` on a recorded run: the report equals the live
summary, the replay reproduces every command and finds a changed controller; bad
input (an empty directory, a non-bag file, a truncated bag) fails clearly."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.system.test_ros_stack import sling_run

SLING = str(Path(sys.executable).parent / "sling")
CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "lab_ideal.yaml")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    code, result = sling_run("lab_ideal", "--runs-dir", str(runs), timeout=120.0)
    assert code == 0, result
    return result


def report(*args, check=True):
    out = subprocess.run([SLING, "report", *map(str, args)], capture_output=True, text=True,
                         timeout=120)
    if check:
        assert out.returncode == 0, out.stderr
    return out


def test_report_equals_the_live_summary(recorded, tmp_path):
    out = json.loads(report(recorded["run_dir"], "--json", "--compare", "--out", tmp_path).stdout)
    got = out["summary"]
    for key in ("mission_time_s", "peak_tension_N", "peak_tension_time_s", "steps",
                "final_kinetic_energy_J", "input_energy_J", "tether_braking_energy_J"):
        assert got[key] == recorded[key], key
    assert got["phases"] == recorded["phases"]
    assert out["live_outcome"] == "complete" and out["supervisor_events"]
    assert out["differences"]["peak_tension_N"]["difference"] == pytest.approx(0.0, abs=1e-12)
    for name in ("mission.png", "mission.svg", "mission.pdf", "telemetry.png", "telemetry.svg",
                 "telemetry.pdf", "summary.md", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0
    md = (tmp_path / "summary.md").read_text()
    assert out["title"] == ("Scenario B (unlimited power), lockstep, complete, control period "
                            "0.01 s") and md.startswith(f"# Recorded run: {out['title']}")
    for words in ("**Outcome: complete**", "![the run](mission.png)",
                  "| deployment | 0.00 s | 8.54 s |",
                  "| peak tension | 2.654 N |", "| payload_mass | 0.05 | kg |",
                  "| peak tension | 2.654 N | 2.654 N | 0 N | +0 % |", "t = 11.86 s: mission complete"):
        assert words in md, words
    figure = (tmp_path / "mission.svg").read_text()  # what it draws, by its text
    for words in ("winch rate", "hub torque", "commanded", "offline prediction", "run − pred.",
                  "tension trip", "nominal", "mission complete"):
        assert words in figure, words
    assert out["differences"]["peak_tension_N"]["relative"] == 0.0
    # the supervisor's live telemetry, one per state of the mission, drawn and summed up
    assert out["telemetry"]["samples"] == recorded["steps"] + 1
    assert out["telemetry"]["peak_tracking_error"] < 0.01
    assert out["telemetry"]["latency_p99_ms"] > 0
    assert "Live telemetry" in (tmp_path / "summary.md").read_text()


def test_report_in_the_paper_s_layout(recorded, tmp_path):
    report(recorded["run_dir"], "--layout", "paper", "--formats", "svg", "--out", tmp_path)
    figure = (tmp_path / "mission.svg").read_text()
    for words in ("(a)", "(b)", "(c)", "(d)", "tether angle", "tether length", "hub rate",
                  "tension"):  # Figs. 2 and 4: unlimited power ends in tension
        assert words in figure, words
    assert "hub torque" not in figure and not (tmp_path / "mission.png").exists()


def test_report_of_the_bag_alone(recorded, tmp_path):
    out = json.loads(report(recorded["bag_path"], "--json", "--formats", "png", "--out",
                            tmp_path).stdout)
    assert out["summary"]["peak_tension_N"] == recorded["peak_tension_N"]
    assert out["mode"] == "lockstep"  # the supervisor's summary says it


def test_report_refuses_a_figure_type_it_cannot_write(recorded, tmp_path):
    out = report(recorded["run_dir"], "--formats", "png,xyz", "--out", tmp_path, check=False)
    assert out.returncode == 2 and "--formats png,xyz: .xyz" in out.stderr, out.stderr
    assert not list(tmp_path.iterdir())  # refused before any work


@pytest.mark.parametrize("make,words", [
    (lambda d: d, ["neither a run directory", "no metadata.yaml"]),
    (lambda d: (d / "notes.txt").write_text("hello") and d / "notes.txt", ["a file, not"]),
    (lambda d: d / "missing", ["no such file or directory"]),
])
def test_report_refuses_what_is_not_a_run(tmp_path, make, words):
    out = report(make(tmp_path), check=False)
    assert out.returncode == 2 and out.stdout == ""
    for w in words:
        assert w in out.stderr, out.stderr


def test_report_refuses_a_truncated_bag(recorded, tmp_path):
    bag = tmp_path / "bag"
    subprocess.run(["cp", "-r", recorded["bag_path"], str(bag)], check=True)
    segment = sorted(bag.glob("*.mcap"))[0]
    segment.write_bytes(segment.read_bytes()[: segment.stat().st_size // 2])
    out = report(bag, check=False)
    assert out.returncode == 2 and "cannot read the bag" in out.stderr, out.stderr


def replay(*args):
    return subprocess.run([SLING, "replay", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_replay_of_a_run_reproduces_every_recorded_command(recorded):
    out = replay(recorded["run_dir"], "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["within_tolerance"] and result["refused_in_replay"] == 0
    # every state of the mission and the hold after it, but maybe the last (the run
    # stopped before its answer)
    assert result["compared"] > recorded["steps"] and result["unanswered_in_recording"] <= 1
    for channel in result["channels"].values():  # the same code on the same states
        assert channel["max_abs_difference"] == 0.0 and channel["beyond_tolerance"] == 0
        assert channel["peak_recorded"] > 0


def test_replay_with_a_changed_controller_fails_naming_where_it_differs(recorded):
    """The angle ramp changed (beta 0.5 -> 0.6): the commands agree until the ramp
    began in the recorded run, at half the length, and differ after."""
    out = replay(recorded["run_dir"], "--config", CONFIG, "--set",
                 "beta=0.6", "--json")
    assert out.returncode == 1, out.stderr
    result = json.loads(out.stdout)
    rate = result["channels"]["winch_rate"]
    assert not result["within_tolerance"] and rate["beyond_tolerance"] > 0
    deployment = next(p for p in recorded["phases"] if p["name"] == "deployment")
    assert deployment["start_s"] < rate["at_t_s"]
    text = replay(recorded["run_dir"], "--config", CONFIG, "--set",
                  "beta=0.6")
    assert text.returncode == 1 and "DIFFERS" in text.stdout and "winch_rate" in text.stdout


def test_replay_through_the_controller_node_over_ros_equals_the_one_in_process(recorded):
    """The executable itself, on a ROS domain of its own, each state waiting for its
    command: the same commands, and so the same differences from the recorded
    ones, as its loop in process (a changed mission: agreement everywhere would
    also be what a replay that ignored the mission showed)."""
    changed = ["--config", CONFIG, "--set", "beta=0.6"]
    local = json.loads(replay(recorded["run_dir"], "--json", *changed).stdout)
    out = replay(recorded["run_dir"], "--json", "--ros", *changed)
    assert out.returncode == 1, out.stderr
    ros = json.loads(out.stdout)
    assert ros["controller"] == "the controller node over ROS"
    assert ros["channels"] == local["channels"] and ros["compared"] == local["compared"]
    assert ros["refused_in_replay"] == 0 and ros["channels"]["winch_rate"]["beyond_tolerance"]


@pytest.mark.parametrize("args,words", [
    (["--tolerance", "-1"], ["--tolerance -1", ">= 0"]),
    (["--set", "beta=0.6"], ["--set", "--config"]),
])
def test_replay_refuses_bad_options(recorded, args, words):
    out = replay(recorded["run_dir"], *args)
    assert out.returncode == 2 and out.stdout == ""
    for w in words:
        assert w in out.stderr, out.stderr
