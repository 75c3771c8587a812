"""The ROS stack as a user runs it: `sling run` starts the three node processes
on a ROS domain of its own (locked for the run), real DDS between them, and
ends every process by its PID. Each wait is bounded by `sling run`'s timeouts
and by the subprocess timeout here."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sling_ros.core.config import load_mission
from sling_ros.nodes import CONTROLLER, RECORDER, SUPERVISOR
from tests.conftest import closed_loop, mission
from tests.ros.test_nodes import read_bag
from tests.processes import (Probe, assert_clean_exits, assert_held, drivers, explicit_domain,
                             sling_command, sling_run)
from tests.rosbag2_format import check_bag


# On two loaded cores a controller stalls for 40 ms now and then: the default silent-
# controller trip (3 periods, tests/faults/test_watchdog.py) would end a run that is
# about something else; a late command still counts as a deadline miss (degraded).
SLOW_CONTROLLER_ALLOWED = ("--command-timeout", "0.5")


def assert_same_as_offline(result: dict, name: str, **overrides):
    offline = closed_loop(name, **overrides).summary
    dt = offline["control_period_s"]
    assert [p["name"] for p in result["phases"]] == [p["name"] for p in offline["phases"]]
    for got, want in zip(result["phases"], offline["phases"]):
        assert got["start_s"] == pytest.approx(want["start_s"], abs=dt)
        assert got["duration_s"] == pytest.approx(want["duration_s"], abs=dt)
    assert result["mission_time_s"] == pytest.approx(offline["mission_time_s"], abs=dt)
    assert result["peak_tension_N"] == pytest.approx(offline["peak_tension_N"], rel=1e-6)
    return offline


def test_lockstep_fig4_reproduces_the_offline_run_and_the_paper_and_is_recorded(tmp_path):
    code, result = sling_run("paper_fig4", "--runs-dir", str(tmp_path))
    assert code == 0 and result["outcome"] == "complete" and result["mode"] == "lockstep"
    assert_clean_exits(result)
    run_dir = Path(result["run_dir"])
    assert run_dir.parent == tmp_path and run_dir.name.endswith("-A")
    assert json.loads((run_dir / "summary.json").read_text())["steps"] == result["steps"]
    assert load_mission(run_dir / "mission.yaml") == mission("paper_fig4")
    messages = read_bag(result["bag_path"])
    stamps = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
              for topic, _, m in messages if topic == "/sling/joint_states"}
    # every step of the run, through the end of the mission, without a gap
    assert set(range(0, (result["steps"] + 1) * 10**9, 10**9)) <= stamps
    answered = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                for topic, _, m in messages if topic == "/sling/joint_commands"}
    assert stamps - {max(stamps)} <= answered <= stamps  # all answered, but maybe the last
    # as rosbag2 reads it (its metadata rules, the MCAP library), decoded independently
    theirs = check_bag(Path(result["bag_path"]))
    assert [(t, s) for t, s, _ in theirs] == [(t, s) for t, s, _ in messages]
    assert all(np.array_equal(a.position, b.position, equal_nan=True)  # telemetry has NaN
               for (_, _, a), (_, _, b) in zip(messages, theirs) if hasattr(a, "position"))
    clocks = {m.clock.sec * 10**9 + m.clock.nanosec for topic, _, m in messages if topic == "/clock"}
    # one /clock per state, none lost (the stop may fall between a /clock and its state)
    assert stamps <= clocks <= stamps | {max(clocks)}
    assert_same_as_offline(result, "paper_fig4")
    assert result["steps"] == closed_loop("paper_fig4").steps
    deployment = next(p for p in result["phases"] if p["name"] == "deployment")
    assert deployment["duration_s"] == pytest.approx(1960.0, rel=0.005)  # the paper
    assert result["peak_tension_N"] == pytest.approx(57e3, rel=0.02)


def test_lockstep_damped_deployment():
    """The closed loop on the tether angle (core/damping.py) through the ROS graph: the
    controller plans the same reference as the offline run and steers the reel by it."""
    code, result = sling_run("paper_fig2", "--set", "deploy_law=damped")
    assert code == 0 and result["outcome"] == "complete"
    offline = assert_same_as_offline(result, "paper_fig2", deploy_law="damped")
    assert result["steps"] == closed_loop("paper_fig2", deploy_law="damped").steps
    assert offline["peak_tension_N"] <= 1.05 * offline["nominal_tension_N"]


def test_lockstep_damped_at_constrained_power():
    """The damped law at constrained power (its settling ramp, core/damping.py) through
    the ROS graph, on a 2 km tether at 5 kW: the same phases, steps and end as offline."""
    short = {"final_length": 2000.0}
    code, result = sling_run("paper_fig5", "--set", "deploy_law=damped",
                             "--set", "final_length=2000")
    assert code == 0 and result["outcome"] == "complete"
    assert [p["name"] for p in result["phases"]][-2:] == ["final_spin", "settling"]
    assert_same_as_offline(result, "paper_fig5", deploy_law="damped", **short)
    assert result["steps"] == closed_loop("paper_fig5", deploy_law="damped", **short).steps
    assert result["final_hub_rate_rad_s"] == pytest.approx(0.05, rel=1e-3)


def test_lockstep_power_constrained_fig6():
    code, result = sling_run("paper_fig6", timeout=400.0)
    assert code == 0 and result["outcome"] == "complete"
    assert_same_as_offline(result, "paper_fig6")
    final = next(p for p in result["phases"] if p["name"] == "final_spin")
    assert final["duration_s"] == pytest.approx(22 * 3600.0, rel=0.02)
    assert result["mission_time_s"] == pytest.approx(36 * 3600.0, rel=0.02)
    assert final["input_energy_J"] == pytest.approx(400e6, rel=0.02)


def test_lockstep_lab_tabletop_spins_up_docked_under_its_actuator_limits():
    """The rig's limits (torque, reel acceleration) and its docked spin-up through the
    graph: the simulator's latch releases on the first reel-out, as offline."""
    code, result = sling_run("lab_tabletop")
    assert code == 0 and result["outcome"] == "complete", result.get("violations")
    assert_clean_exits(result)
    assert_same_as_offline(result, "lab_tabletop")
    assert result["steps"] == closed_loop("lab_tabletop").steps
    assert result["final_length_m"] == pytest.approx(mission("lab_tabletop").final_length, rel=1e-6)


def test_realtime_run_completes_a_lab_mission():
    """At 100 Hz on the wall clock. Idle it completes; a loaded machine may make
    commands late, and then the run must say so: degraded, with the violations."""
    code, result = sling_run("lab_ideal", "--mode", "realtime", *SLOW_CONTROLLER_ALLOWED,
                             timeout=120.0)
    assert result["mode"] == "realtime" and result["completed"]
    assert (code, result["outcome"], bool(result["violations"])) in (
        (0, "complete", False), (4, "degraded", True)), result["violations"]
    assert_clean_exits(result)
    timing = result["timing"]
    assert abs(timing["states"] - result["steps"]) <= 1  # those after the first answered one
    assert timing["command_deadline_ms"] == 10.0
    assert [p["name"] for p in result["phases"]] == ["initial_spin", "deployment", "final_spin"]
    assert result["final_length_m"] == pytest.approx(1.0, rel=1e-6)
    # commands held across late wall-clock ticks make it differ from lockstep, but not much
    assert result["mission_time_s"] == pytest.approx(closed_loop("lab_ideal").summary[
        "mission_time_s"], rel=0.3)


def test_a_realtime_run_that_cannot_keep_up_is_not_reported_complete():
    """At 1 kHz on the wall clock this machine's loop does not keep up (commands come
    late; once the tether went slack, then 4.2e8 N, and the run was reported
    complete). Whatever the machine: complete only if it matched the offline run."""
    offline = closed_loop("lab_ideal", control_period=0.001).summary
    code, result = sling_run("lab_ideal", "--mode", "realtime", "--set",
                             "control_period=0.001", timeout=120.0)
    timing = result["timing"]
    if result["outcome"] == "complete":
        assert code == 0 and not result["violations"]
        assert result["peak_tension_N"] == pytest.approx(offline["peak_tension_N"], rel=0.02)
        assert timing["deadline_miss_fraction"] <= 0.01
    else:
        assert (code, result["outcome"]) in ((1, "tripped"), (4, "degraded")), result["error"]
        assert result["violations"]  # named
    assert result["peak_tension_N"] < 1.25 * offline["peak_tension_N"]  # never ran away


@pytest.mark.parametrize("action", ["hold", "abort"])
def test_a_tension_trip_holds_or_aborts_and_every_process_exits_cleanly(action):
    peak = closed_loop("lab_ideal").summary["peak_tension_N"]
    code, result = sling_run("lab_ideal", "--tension-trip", str(0.6 * peak),
                             "--trip-action", action, timeout=120.0)
    assert code == 1
    assert_clean_exits(result)
    events = [e["event"] for e in result["events"]]
    assert any(e.startswith("trip: tension ") for e in events)
    assert result["violations"][0].startswith("tension ")
    if action == "hold":
        assert result["outcome"] == "tripped" and result["held"]
        assert any(e.startswith("sling held: winch stopped, hub at ") for e in events)
    else:
        assert result["outcome"] == "aborted"
        assert "mode abort: trip" in events


def test_a_slack_tether_in_the_simulator_trips_and_the_sling_is_held():
    """The simulator's tether goes slack in its first step (a reel accelerating faster
    than the tether pulls, tests/unit/test_slack.py): the run is not complete, the
    supervisor trips, on the simulator's report or on the slack sample that follows it
    (whichever it hears first), and the sling is held."""
    code, result = sling_run("lab_ideal", "--set", "winch_accel_limit=1.0", timeout=120.0)
    assert code == 1 and result["outcome"] == "tripped" and result["held"]
    assert result["violations"][0].startswith(
        ("simulator: slack tether within 0.01 s after t = 0 s", "slack tether: tension -"))
    assert_clean_exits(result)


def test_motor_drivers_replace_the_simulator(tmp_path):
    """`--mode drivers`: a plant started apart from `sling run` (here the simulator
    process in realtime mode, standing in for motor drivers) serves the topics; the
    controller, supervisor and recorder run against it unchanged and leave it running."""
    domain = explicit_domain()
    with drivers(tmp_path, domain) as plant:
        started = time.time()
        code, result = sling_run("lab_ideal", "--mode", "drivers", "--domain", str(domain),
                                 "--runs-dir", str(tmp_path / "runs"),
                                 *SLOW_CONTROLLER_ALLOWED, timeout=120.0)
        assert result["mode"] == "drivers" and result["completed"]
        assert (code, result["outcome"], bool(result["violations"])) in (
            (0, "complete", False), (4, "degraded", True)), result["violations"]
        assert result["ros_domain_id"] == domain
        # `sling run` saw the drivers hold the final state once it had stopped the controller
        hold = result["drivers_hold"]
        assert hold["why_not"] is None and hold["states"] > 10
        assert hold["hub_rate_rad_s"] == pytest.approx(6.0, rel=0.01) and hold["winch_rate_m_s"] == 0
        assert result["node_exit_codes"] == {
            CONTROLLER.executable: 0, SUPERVISOR.executable: 0, RECORDER.executable: 0}
        assert plant.poll() is None  # not started by `sling run`, not stopped by it
        assert [p["name"] for p in result["phases"]] == ["initial_spin", "deployment", "final_spin"]
        assert result["final_length_m"] == pytest.approx(1.0, rel=1e-6)
        messages = check_bag(Path(result["bag_path"]))
        states = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                  for topic, _, m in messages if topic == "/sling/joint_states"}
        commands = [m for topic, _, m in messages if topic == "/sling/joint_commands"]
        answered = sorted(c.header.stamp.sec * 10**9 + c.header.stamp.nanosec for c in commands)
        assert set(answered) <= states  # the first answered state too: it followed the start
        # the controller answers the newest state (latest-sample QoS): a state may be
        # skipped when a newer one is there first, and the supervisor counts it as a miss
        assert answered == sorted(set(answered))  # each answered once, in order
        ordered = sorted(states)
        span = ordered[ordered.index(answered[0]):ordered.index(answered[-1]) + 1]
        assert len(answered) >= 0.9 * len(span), (len(answered), len(span))
        assert len(answered) >= 0.95 * result["steps"]
        # no simulator of ours: the bag is stamped on the wall clock, during the run
        ended = time.time()
        outside = [(topic, t) for topic, t, _ in messages if not started <= t / 1e9 <= ended]
        assert not outside, f"{len(outside)} receive times outside {started}..{ended}: {outside[:5]}"
        # after the run, the drivers hold the final state by themselves (their command
        # watchdog): once the hub ran away on the last command, 6 -> 12.9 rad/s in 8 s
        with Probe(domain, "after_run_probe") as probe:
            probe.spin_until(lambda: probe.states, 15.0, "the drivers' states")
            probe.spin_for(2.0)
            after = [s for _, s in probe.states]
        assert len(after) > 50
        assert after[0].state.theta_dot == pytest.approx(6.0, rel=0.01)  # the final rate
        assert_held(after, rel=1e-4)


def test_drivers_mode_needs_a_domain_and_says_what_is_missing():
    code, result = sling_run("lab_ideal", "--mode", "drivers", timeout=60.0)
    assert code == 2 and "--domain" in result["error"]
    domain = explicit_domain()
    code, result = sling_run("lab_ideal", "--mode", "drivers", "--domain", str(domain),
                             "--startup-timeout", "4", timeout=60.0)
    assert code == 2
    assert f"ROS domain {domain}" in result["error"]
    assert "the motor drivers publishing /sling/joint_states" in result["error"]
    assert "the motor drivers subscribing /sling/joint_commands" in result["error"]
    assert "start service" not in result["error"]  # the controller did come up


def test_drivers_publishing_best_effort_are_named(monkeypatch):
    """A plant whose state the contract's reliable subscriptions cannot match is
    refused at start-up, naming it, instead of a run that never starts moving."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    from sling_ros.ros import names, qos
    domain = explicit_domain()
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    rig = rclpy.create_node("rig_drivers", context=context)
    rig.create_publisher(JointState, names.STATE, qos_profile_sensor_data)
    rig.create_subscription(JointState, names.COMMAND, lambda msg: None, qos.STREAM)
    try:
        code, result = sling_run("lab_ideal", "--mode", "drivers", "--domain", str(domain),
                                 "--startup-timeout", "5", timeout=60.0)
    finally:
        rig.destroy_node()
        rclpy.try_shutdown(context=context)
    assert code == 2
    assert ("the motor drivers publishing /sling/joint_states reliably (found best effort "
            "from rig_drivers)") in result["error"]
    assert "subscribing /sling/joint_commands" not in result["error"]  # that part is there


def test_a_node_that_ignores_sigint_is_killed_after_printing_its_stacks(tmp_path, monkeypatch):
    """stop_nodes on a process that, like a hung node, ignores SIGINT: it gets the
    nodes' stack-dump signal (registered as run_node registers it), then SIGKILL."""
    from sling_ros.launcher import processes as run
    monkeypatch.setattr(run, "STOP_GRACE", 0.5)
    log = tmp_path / "hung.log"
    script = ("import faulthandler, signal, sys, time\n"
              "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
              "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
              "print('ready', flush=True)\n"
              "def stuck_in_publish():\n    time.sleep(60)\n"
              "stuck_in_publish()\n")
    with log.open("w") as out:
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 20
    while "ready" not in log.read_text():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    assert run.DUMP_STACKS == signal.SIGUSR1
    assert run.stop_nodes([("hung", proc)]) == {"hung": -signal.SIGKILL}
    assert "in stuck_in_publish" in log.read_text()


def test_run_json_is_the_one_object_on_stdout_whatever_the_middleware_logs(tmp_path):
    """Fast DDS logs to the process's stdout: here it cannot read the profiles file a
    user's environment names (a stale shared-memory lock does the same). `sling run
    --json` still prints its one JSON object there, and the log goes to stderr."""
    env = {**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": str(tmp_path / "missing.xml")}
    out = subprocess.run(sling_command("lab_ideal", "--timeout", "90"), env=env,
                         capture_output=True, text=True, timeout=120)
    assert "XMLPARSER" in out.stderr, out.stderr[-2000:]
    result = json.loads(out.stdout)
    assert result["outcome"] == "complete" and out.returncode == 0, result
