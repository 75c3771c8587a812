"""The supervisor's limits set while it runs, as a user sets them: through its
parameter services (`sling param` here; `ros2 param set` on a ROS installation
reaches the same services). Real processes on a ROS domain of their own, started
and ended by PID, every wait bounded."""
from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest

from sling_ros.core.simulate import simulate
from sling_ros.nodes import COMMAND_TIMEOUT, CONTROLLER, SIM, SUPERVISOR
from tests.conftest import mission
from tests.processes import SLING, realtime_graph, wait


def test_a_trip_limit_and_action_set_mid_mission_act_and_are_events():
    """Mid-deployment, tension_trip 1.5 N and trip_action abort, both at once: the
    tabletop tension passes 1.5 N in the final spin (2.65 N at the end offline), so
    the mission aborts there, held, with both changes among its events and the new
    limits in the supervisor's diagnostics. A value out of range and a key fixed at
    start-up are refused by the node itself, and change nothing. (The setter is a
    node that joined before the start: a participant joining mid-mission can stall
    the loop, an open defect documented in msg_docs/interfaces.md.)"""
    ms = mission("lab_ideal")
    offline = simulate(ms)
    crossing = offline.series["t"][np.argmax(offline.series["tension"] >= 1.5)]
    specs = (SIM, CONTROLLER, SUPERVISOR)
    # a controller silent for 0.5 s trips, not for the default 30 ms: this host's rclpy
    # round trip reaches 25 ms idle (ROS_ON_THIS_MACHINE.md), and 1 run in 4 tripped
    # so before the tension could (the default is the fault tests' subject)
    with realtime_graph(ms, specs, name="param_probe",
                        options={COMMAND_TIMEOUT.name: 0.5}) as graph:
        watcher = graph.watcher
        watcher.watch_states()
        assert watcher.start_mission()[0]
        wait(watcher, lambda: watcher.sim_time > 1.0, 30.0, "deploying")
        for refused, why in (({"tension_trip": -5.0}, "tension_trip = -5: outside"),
                             ({"final_length": 2.0}, "read-only"),
                             ({"tension_trip": 1.5, "payload_mass": 1.0}, "read-only")):
            done, reason = watcher.set_parameters(SUPERVISOR.name, refused)
            assert done is False and why in reason, reason
        done, reason = watcher.set_parameters(SUPERVISOR.name,
                                              {"tension_trip": 1.5, "trip_action": "abort"})
        assert done, reason
        wait(watcher, lambda: watcher.supervisor.get("tension_trip_N") == "1.5", 5.0,
             "the new limit in the diagnostics")
        assert watcher.supervisor["trip_action"] == "abort"
        wait(watcher, lambda: watcher.finished, 40.0, "the supervisor's summary")
        summary = watcher.summary
        assert summary["outcome"] == "aborted", summary["violations"]
        violation = summary["violations"][0]
        assert violation.startswith("tension ") and ">= trip 1.5 N" in violation, violation
        tripped = float(violation.rsplit("t = ", 1)[1].rstrip(" s)"))
        assert abs(tripped - crossing) < 0.1, (tripped, crossing)  # offline: 11.27 s
        events = [e["event"] for e in summary["events"]]
        assert any(e.startswith("tension_trip set to 1.5 N (was ") for e in events), events
        assert "trip_action set to abort (was hold)" in events
        # the plant's own states: the hub held at its rate of the trip, short of the
        # final spin's end, the winch still
        ended = time.monotonic()  # (the probe may still take a state of before it)
        wait(watcher, lambda: time.monotonic() > ended + 1.2, 5.0, "a second")
        held = [s for wall, s in watcher.states if wall > ended + 0.2]
        assert len(held) > 20
        assert all(s.length_rate == 0.0 for s in held)
        rates = [s.theta_dot for s in held]
        # The controller's hold, at one rate in most states, kicked off it when the
        # simulator's pacer ticks late and steps twice on one command (measured on an
        # idle host: pacer ticks up to 16 ms late, kicks of 0.3-2.5 % that the hold
        # takes back by half each period, no watchdog event, no stale command): within
        # the 5 % msg_docs/interfaces.md (Safety) gives it at the tabletop's end for
        # commands 3 periods late. (Not held, the final spin would take the hub 16 %
        # up in that second, at no rate for long.)
        hold = np.median(rates)
        at_rate = np.mean([abs(r - hold) <= 1e-3 * hold for r in rates])
        assert at_rate >= 0.5 and max(abs(r - hold) for r in rates) <= 0.05 * hold, rates
        assert hold < 0.99 * offline.summary["final_hub_rate_rad_s"]
    assert graph.codes == {spec.executable: 0 for spec in specs}, graph.codes


def test_sling_param_sets_a_running_supervisor_and_names_what_it_refuses():
    """`sling param` from a shell, against a supervisor process: set (exit 0, the
    diagnostics show it), refused by the node (exit 2, its reason), no supervisor on
    the domain (exit 2), and what it refuses before any ROS."""
    ms = mission("lab_ideal")
    def param(*args):
        return subprocess.run([SLING, "param", *args, "--domain", str(graph.domain)],
                              capture_output=True, text=True, timeout=60)
    with realtime_graph(ms, (SUPERVISOR,), name="param_probe",
                        ready=lambda watcher: watcher.supervisor) as graph:  # it reports
        watcher = graph.watcher
        out = param("tension_trip=2.5", "tension_filter_time=0.05")
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == ("sling_supervisor: tension_trip = 2.5, "
                                      "tension_filter_time = 0.05")
        wait(watcher, lambda: watcher.supervisor.get("tension_trip_N") == "2.5", 5.0,
             "the new limit in the diagnostics")
        assert watcher.supervisor["tension_filter_time_s"] == "0.05"
    assert graph.codes == {SUPERVISOR.executable: 0}, graph.codes
    out = param("tension_trip=3", "--timeout", "3")  # nobody there now
    assert out.returncode == 2 and "no node sling_supervisor on ROS domain" in out.stderr
    for args, words in ((["final_length=2"], "KEY one of tension_warn"),
                        (["tension_trip=-5"], "tension_trip = -5: outside"),
                        (["tension_trip=null"], "give a value"),
                        (["trip_action=stop"], "trip_action = 'stop': must be one of hold, abort"),
                        (["tension_trip=2", "--domain", "102"], "--domain 102")):
        out = subprocess.run([SLING, "param", *args, *([] if "--domain" in args else
                                                         ["--domain", "0"])],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and words in out.stderr, (args, out.stderr)
