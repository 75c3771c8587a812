"""Faults injected from outside the code, judged from the plant's own states: the
controller, the simulator or the supervisor process frozen by SIGSTOP in a
realtime run. Real processes on a ROS
domain of their own, started and ended by PID, every wait bounded."""
from __future__ import annotations

import signal
import time

import pytest

from sling_ros.nodes import CONTROLLER, SIM, SUPERVISOR, SUPERVISOR_TIMEOUT
from sling_ros.ros import names
from tests.conftest import mission
from tests.processes import (HostStarved, assert_held, realtime_graph, rerun_if_starved,
                             starved, wait)

FREEZE = 1.5  # s wall the controller is stopped for
SETTLE = 0.25  # s wall after the freeze begins: the 30 ms watchdog has fired by then


def freeze_when_deploying(graph, spec, states, seconds: float) -> float:
    """Start the mission; once the tether is deploying, stop `spec`'s process for
    `seconds` (SIGSTOP, then SIGCONT); when the freeze began (time.monotonic())."""
    watcher = graph.watcher
    assert watcher.start_mission()[0]
    wait(watcher, lambda: states and states[-1][1].state.length > 0.2, 30.0, "deploying")
    frozen_at = time.monotonic()
    graph.process(spec).send_signal(signal.SIGSTOP)
    try:
        wait(watcher, lambda: time.monotonic() > frozen_at + seconds, seconds + 5.0, "the freeze")
    finally:
        graph.process(spec).send_signal(signal.SIGCONT)
    return frozen_at


def test_a_frozen_controller_leaves_the_sling_held_by_the_simulator():
    """Without a watchdog the simulator integrates the last command on and on: the
    winch goes on reeling out and the hub on accelerating. With it, within its
    timeout (3 control periods, 30 ms here) the plant's own states show the winch
    stopped and the hub held at its rate; the supervisor trips on the silent
    controller, so after SIGCONT the sling stays held."""
    ms = mission("lab_ideal")
    specs = (SIM, CONTROLLER, SUPERVISOR)
    with realtime_graph(ms, specs) as graph:
        watcher, states = graph.watcher, graph.record_states()  # (wall time received, sample)
        frozen_at = freeze_when_deploying(graph, CONTROLLER, states, FREEZE)
        # when each state was published (rtf 1: stamp - offset on the wall clock), from
        # the least delayed one: on a loaded machine this probe receives late
        offset = max(s.t - wall for wall, s in states if s.state.length > 0.2)  # running
        held = [s for _, s in states if frozen_at + SETTLE < s.t - offset < frozen_at + FREEZE]
        assert len(held) > 50, "the simulator went on publishing during the freeze"
        assert held[-1].t - held[0].t > 0.5 * (FREEZE - SETTLE)  # sim time went on
        assert all(s.state.length_rate == 0.0 for s in held)  # winch stopped
        assert held[-1].state.length == held[0].state.length < ms.final_length
        rate = held[0].state.theta_dot
        assert rate > 2.9  # the deployment rate (3 rad/s), not dragged down
        assert all(s.state.theta_dot == pytest.approx(rate, rel=1e-3) for s in held)
        # the supervisor saw the state go unanswered: a trip, named, and the hold
        wait(watcher, lambda: watcher.finished, 30.0, "the supervisor's summary")
        summary = watcher.summary
        assert summary["outcome"] == "tripped" and summary["held"], (summary["events"], summary["lost"])
        assert summary["violations"][0].startswith("controller silent: a state unanswered")
        # commands again, but a controller that went silent is not trusted until an
        # operator resumes: it obeys the supervisor's hold, the sling stays held
        resumed = time.monotonic()
        wait(watcher, lambda: time.monotonic() > resumed + 1.0, 5.0, "a second")
        after = [s for wall, s in states if wall > resumed + 0.2]
        assert len(after) > 50
        assert all(s.state.length_rate == 0.0 for s in after)
        assert after[-1].state.length == held[-1].state.length
        # held steady by the controller's own hold, which holds the rate it takes over
        # at: within 1.2 % of the simulator's for commands 0-3 periods late (SafeHold;
        # measured under a busy loop: 1.8e-4 once, against 3e-7 usually)
        taken = after[0].state.theta_dot
        assert all(s.state.theta_dot == pytest.approx(taken, rel=1e-3) for s in after)
        assert taken == pytest.approx(rate, rel=0.012)
    assert graph.codes == {spec.executable: 0 for spec in specs}, graph.codes


@rerun_if_starved
def test_a_stalled_simulator_is_not_a_silent_controller():
    """The simulator's process stopped for twice its watchdog's timeout (SIGSTOP),
    the controller alive: nothing was published that it could have answered, so
    after SIGCONT the simulator's watchdog must not fire. (The controller, seeing
    the gap in the states' stamps, holds until the supervisor's next mode message,
    0.05 s at most: it cannot tell whose stall it was, nor whether the supervisor
    tripped meanwhile.) The plant's own states deploy again, the simulator counts
    no watchdog event, the mission reaches its end state."""
    ms = mission("lab_ideal")
    specs = (SIM, CONTROLLER, SUPERVISOR)
    stall = 2 * 3 * ms.control_period  # s wall: twice the default timeout (rtf 1)
    with realtime_graph(ms, specs) as graph:
        watcher, states = graph.watcher, graph.record_states()  # (wall time received, sample)
        simulator = graph.process(SIM)
        assert watcher.start_mission()[0]
        wait(watcher, lambda: states and states[-1][1].state.length > 0.2, 30.0, "deploying")
        stalled_at = states[-1][1].t  # s, mission time
        simulator.send_signal(signal.SIGSTOP)
        try:
            time.sleep(stall)
        finally:
            simulator.send_signal(signal.SIGCONT)
        resumed = time.monotonic()
        wait(watcher, lambda: watcher.finished, 30.0, "the supervisor's summary")
        wait(watcher, lambda: time.monotonic() > resumed + 2.5, 5.0, "the simulator's report")
        summary = watcher.summary
        trips = [e["t_s"] for e in summary["events"] if e["event"].startswith("trip")]
        if trips and trips[0] > stalled_at + 1.0 and starved(summary):  # (once in CI: 10 s on)
            raise HostStarved(f"tripped {trips[0] - stalled_at:.3g} s after the stall on a "
                              f"starved host: {summary['violations']}, {summary['timing']}")
        # the stall alone fires nothing; a host that starved the controller beyond the
        # stall's own late states can, rightly (once in CI at 37 % CPU steal), and the
        # supervisor's timing then shows it
        watchdog = int(watcher.simulator[names.WATCHDOG_EVENTS_KEY])
        assert watchdog == 0 or starved(summary), (watcher.simulator, summary["timing"])
        # the end state reached, nothing tripped or held. The stall costs the states the
        # controller holds on after SIGCONT: 4-5 of ~1190 answered late (0.4 %) on an
        # idle host. A starved host adds its own misses (1.18 % once in CI) and past 1 %
        # the supervisor rightly calls the mission degraded, for that and nothing else
        why = (summary["violations"], summary["timing"])
        assert summary["outcome"] in ("complete", "degraded") and not summary["held"], why
        if summary["outcome"] == "degraded":
            assert [v[:16] for v in summary["violations"]] == ["deadline misses "], why
        after = [s for wall, s in states if wall > resumed]
        assert len(after) > 50, "the simulator did not go on publishing"
        reeling = [wall - resumed for wall, s in states
                   if wall > resumed + 0.05 and s.state.length_rate > 0.0]
        assert reeling and reeling[0] < 0.5, "the winch did not reel out again"
        assert after[-1].state.length == pytest.approx(ms.final_length, abs=1e-3)
    assert graph.codes == {spec.executable: 0 for spec in specs}, graph.codes


def test_a_frozen_supervisor_leaves_the_sling_held_by_the_controller():
    """Stopped, the supervisor could trip nothing: the controller, its mode unheard for
    supervisor_timeout (0.5 s), holds the sling, as the plant's own states show while
    it is stopped. Running again, it sees the gap in its own timer: it blames neither
    the controller nor the plant for what it missed, and trips as stalled itself; the
    sling stays held, and every process exits by itself."""
    ms = mission("lab_ideal")
    specs = (SIM, CONTROLLER, SUPERVISOR)
    timeout = SUPERVISOR_TIMEOUT.default
    with realtime_graph(ms, specs) as graph:
        watcher, states = graph.watcher, graph.record_states()  # (wall time received, sample)
        frozen_at = freeze_when_deploying(graph, SUPERVISOR, states, timeout + FREEZE)
        # when each state was published (rtf 1), from the least delayed one (see above)
        offset = max(s.t - wall for wall, s in states if s.state.length > 0.2)
        held = [s for _, s in states
                if frozen_at + timeout + SETTLE < s.t - offset < frozen_at + timeout + FREEZE]
        assert len(held) > 50, "the simulator went on publishing during the freeze"
        # the controller's hold, its commands a period late or more: within the 1.2 %
        # msg_docs/interfaces.md (Safety) gives for it mid-deployment; the winch still
        assert_held(held, rel=0.012)
        assert held[0].state.length < ms.final_length and held[0].state.theta_dot > 2.9
        wait(watcher, lambda: watcher.finished, 60.0, "the supervisor's summary")
        ended = time.monotonic()
        wait(watcher, lambda: time.monotonic() > ended + 1.5, 5.0, "a second more")
        after = [s for wall, s in states if wall > ended + 0.5]
        assert len(after) > 50, "the simulator did not go on publishing"
        summary = watcher.summary
        said = {k: summary.get(k) for k in ("outcome", "lost", "violations", "events")}
        assert summary["violations"][0].startswith("supervisor stalled: it did not run for "), \
            said
        # Fast DDS can drop its shared-memory path to a reader stopped beyond its 1 s
        # health check (msg_docs/interfaces.md, Recording; seen here under two busy
        # loops): the supervisor then hears no more states, though the simulator goes
        # on publishing them (`after`), and fails the mission, after its stall's trip
        if summary["lost"]:
            assert summary["outcome"] == "failed", said
            assert summary["lost"].startswith("plant silent: no new state for "), said
        else:
            assert summary["outcome"] == "tripped", said
        assert_held(after, rel=0.012)
    assert graph.codes == {spec.executable: 0 for spec in specs}, graph.codes
