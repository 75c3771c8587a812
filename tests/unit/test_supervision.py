"""Supervision from measured state: phase tracking, mission start, measured ledger;
and the controller's hold / resume / abort."""
import pytest

from sling_ros.core.controller import MissionController
from sling_ros.core.phases import PhaseSequence, prepare
from sling_ros.core.plant import Plant
from sling_ros.core.simulate import state_at
from sling_ros.core.supervision import MeasuredRun, MissionStart, Sample
from sling_ros.core.timebase import nanoseconds, run_time_limit, sample_time
from sling_ros.core.vocabulary import ABORTED, COMPLETE
from tests.conftest import closed_loop, mission


def replay(name, keep_all=True, **changes):
    """Feed an offline run's samples to the supervision objects, as the node will."""
    run = closed_loop(name, **changes)
    s = run.series
    setup = prepare(run.mission)
    tracker, measured = PhaseSequence(setup), MeasuredRun(setup, keep_all=keep_all)
    for k in range(len(s["t"])):
        st = state_at(s, k)
        entered = len(tracker.transitions)
        tracker.update(s["t"][k], st)
        measured.add(s["t"][k], st, s["torque"][k], s["tension"][k],
                     pin=len(tracker.transitions) != entered)
    return run, tracker, measured


@pytest.mark.parametrize("name", ["paper_fig4", "paper_fig5", "paper_fig6", "lab_ideal"])
def test_the_supervisors_constant_memory_ledger_summarises_exactly_as_every_sample(name):
    run, tracker, everything = replay(name)
    _, _, constant = replay(name, keep_all=False)
    assert constant.summary(tracker.transitions) == everything.summary(tracker.transitions)
    assert constant.samples == everything.samples == len(run.series["t"])
    kept = len(constant.series()["t"])
    assert kept <= len(tracker.transitions) + 2  # the first, the pinned, the peak, the last


@pytest.mark.parametrize("name", ["paper_fig4", "paper_fig6", "lab_ideal"])
def test_tracker_and_measured_summary_equal_the_run(name):
    run, tracker, measured = replay(name)
    got = measured.summary(tracker.transitions)
    want = run.summary
    assert [p["name"] for p in got["phases"]] == [p["name"] for p in want["phases"]]
    dt = run.mission.control_period
    for a, b in zip(got["phases"], want["phases"]):
        assert a["start_s"] == pytest.approx(b["start_s"], abs=dt)
        assert a["duration_s"] == pytest.approx(b["duration_s"], abs=dt)
    assert got["mission_time_s"] == pytest.approx(want["mission_time_s"], abs=dt)
    assert got["peak_tension_N"] == want["peak_tension_N"]
    # measured ledger vs the plant's integrated one: equal to the plant's ledger closure
    scale = want["input_energy_J"]
    for key in ("final_kinetic_energy_J", "input_energy_J", "tether_braking_energy_J"):
        assert got[key] == pytest.approx(want[key], abs=1e-6 * scale), key


HELD_RATE_TOL = 1e-3  # relative; measured at most 1.1e-4 (Fig. 4: the swing as the reel stops)


def test_hold_resume_continues_the_schedule_and_abort_stops():
    ms = mission("paper_fig4")
    setup = prepare(ms)
    ic = setup.initial
    plant, ctrl = Plant(setup.params, ic.state, ic.input_energy), MissionController(setup)
    dt, k = ms.control_period, 0
    length_before = rate_before = None
    while True:
        t = sample_time(ic.time, k, dt)
        if k == 500:
            ctrl.hold(t)
            length_before, rate_before = plant.state.length, plant.state.theta_dot
        if k == 800:
            assert plant.state.length == length_before  # winch stopped
            ctrl.resume(t)
        cmd = ctrl.command(t, plant.state)
        if 500 <= k < 800:  # the safe hold: winch stopped, the hub rate held
            assert cmd.winch_rate == 0.0 and cmd.phase == "deployment"
            assert plant.state.theta_dot == pytest.approx(rate_before, rel=HELD_RATE_TOL)
        if ctrl.complete:
            break
        plant.step(dt, cmd.torque, cmd.winch_rate)
        k += 1
    deployment = dict(ctrl.transitions)
    assert deployment[COMPLETE] - deployment["deployment"] == pytest.approx(1966.0 + 300.0)
    ctrl.abort(t)
    rate = plant.state.theta_dot
    for j in range(1, 200):  # the same safe hold, for good
        cmd = ctrl.command(t + j * dt, plant.state)
        assert ctrl.aborted and cmd.phase == ABORTED and cmd.winch_rate == 0.0
        plant.step(dt, cmd.torque, cmd.winch_rate)
        assert plant.state.theta_dot == pytest.approx(rate, rel=HELD_RATE_TOL)


def test_a_mission_overruns_past_its_time_limit_on_the_schedules_clock():
    """3 x the plan + 100 periods from the first state, the time of a hold not counted
    (the offline run stops there; the supervisor trips there)."""
    setup = prepare(mission("lab_ideal"))
    t0, s0, dt = setup.initial.time, setup.initial.state, setup.mission.control_period
    limit = run_time_limit(setup.plan.mission_time, dt)
    seq = PhaseSequence(setup)
    assert seq.overrun(t0 + 2 * limit, s0) is None  # not started
    seq.update(t0, s0)
    assert seq.overrun(t0 + limit, s0) is None
    why = seq.overrun(t0 + limit + dt, s0)
    assert why.startswith(f"mission overrun: {limit + dt:.6g} s on its schedule, beyond "
                          f"{limit:.6g} s (3 x the planned ") and "in deployment with the hub at 3 of" in why
    seq.hold(t0 + 1.0)
    assert seq.overrun(t0 + limit + 50.0, s0) is None  # held: the clock stands
    seq.resume(t0 + 101.0)
    assert seq.overrun(t0 + limit + 100.0, s0) is None
    assert seq.overrun(t0 + limit + 100.0 + dt, s0) is not None


@pytest.mark.parametrize("name,k_hold", [("lab_ideal", 400), ("paper_fig6", 3000)])
def test_the_safe_hold_keeps_the_hub_turning_on_a_light_hub_and_at_constant_power(name, k_hold):
    """Zero torque let the tether drag the tabletop hub from 4.3 to 0.07 rad/s in
    0.07 s; the safe hold keeps the rate the hold began at (Fig. 6: within the
    5 kW power limit, which the plant applies)."""
    setup = prepare(mission(name))
    ic, dt = setup.initial, setup.mission.control_period
    plant, ctrl = Plant(setup.params, ic.state, ic.input_energy), MissionController(setup)
    for k in range(k_hold + 300):
        t = sample_time(ic.time, k, dt)
        if k == k_hold:
            ctrl.hold(t)
            rate = plant.state.theta_dot
        cmd = ctrl.command(t, plant.state)
        applied = plant.step(dt, cmd.torque, cmd.winch_rate)
        if k >= k_hold:
            assert plant.state.theta_dot == pytest.approx(rate, rel=HELD_RATE_TOL)
            assert abs(applied.torque * plant.state.theta_dot) <= setup.params.power_limit * 1.01
    assert plant.state.length_rate == 0.0


def test_the_mission_starts_at_the_first_answered_state_on_any_clock():
    """MissionStart: the simulator's clock is mission time (offset exactly 0, times
    unchanged); a driver's clock has its own origin (1.7e9 s here), and the states
    streamed before the first command are not the mission's."""
    for name in ("paper_fig5", "lab_ideal"):  # a spin-up before the first sample, and none
        setup = prepare(mission(name))
        t0, dt = setup.initial.time, setup.mission.control_period
        state = setup.initial.state
        for origin in (0, 1_700_000_000 * 10**9):
            start = MissionStart(setup, keep=3)
            stamps = [origin + nanoseconds(t0 + k * dt) for k in range(-3, 4)]  # t0 at [3]
            for i in (0, 1, 2, 4, 3):  # streamed, one out of order; the last three kept
                assert start.add(Sample(stamps[i], stamps[i] / 1e9, state, 0.0, 1.0)) == []
            ready = start.begin(stamps[3])  # the first command answers the state at t0
            assert start.offset == origin / 1e9
            assert [s.stamp_ns for s in ready] == stamps[3:5]  # from the start on, in order
            if origin == 0:
                assert [s.t for s in ready] == [ns / 1e9 for ns in stamps[3:5]]  # unchanged
            assert [s.t for s in ready] == pytest.approx([t0, t0 + dt], abs=1e-6)
            later = start.add(Sample(stamps[5], stamps[5] / 1e9, state, 0.0, 1.0))
            assert [s.t for s in later] == [pytest.approx(t0 + 2 * dt, abs=1e-6)]
            assert start.begin(stamps[6]) == []  # only the first command starts it


def test_the_control_loop_holds_on_the_mode_and_after_a_stall_until_the_next_mode():
    """core.controller.StateAnswerer, the control node's loop (and `sling replay`'s)."""
    from sling_ros.core.controller import StateAnswerer
    from sling_ros.core.vocabulary import MODE_HOLD, MODE_RUN
    setup = prepare(mission("lab_ideal"))
    dt = setup.mission.control_period
    loop = StateAnswerer(MissionController(setup), nanoseconds(3 * dt))
    s = setup.initial.state
    step = nanoseconds(dt)
    cmd, note = loop.answer(Sample(0, 0.0, s, 0.0, 0.0))
    assert cmd is not None and note is None and not loop.controller.held
    loop.hear_mode(MODE_HOLD)
    cmd, _ = loop.answer(Sample(step, dt, s, 0.0, 0.0))
    assert loop.controller.held and cmd.winch_rate == 0.0
    loop.hear_mode(MODE_RUN)
    loop.answer(Sample(2 * step, 2 * dt, s, 0.0, 0.0))
    assert not loop.controller.held
    cmd, note = loop.answer(Sample(10 * step, 10 * dt, s, 0.0, 0.0))  # a gap of 8 periods: a stall
    assert cmd is not None and "holding until the supervisor's next mode" in note
    assert loop.controller.held
    loop.answer(Sample(11 * step, 11 * dt, s, 0.0, 0.0))
    assert loop.controller.held  # no mode message since
    loop.hear_mode(MODE_RUN)
    loop.answer(Sample(12 * step, 12 * dt, s, 0.0, 0.0))
    assert not loop.controller.held
    cmd, note = loop.answer(Sample(5 * step, 5 * dt, s, 0.0, 0.0))  # older than the last answered
    assert cmd is None and "before the last answered one" in note
    # the supervisor not heard (silent, or its topic not its own): the same hold, until a
    # mode message says whether it tripped meanwhile
    cmd, note = loop.answer(Sample(13 * step, 13 * dt, s, 0.0, 0.0), supervised=False)
    assert loop.controller.held and cmd.winch_rate == 0.0
    assert "the supervisor not heard" in note
    loop.answer(Sample(14 * step, 14 * dt, s, 0.0, 0.0))
    assert loop.controller.held  # heard again, but no mode message yet
    loop.hear_mode(MODE_RUN)
    cmd, note = loop.answer(Sample(15 * step, 15 * dt, s, 0.0, 0.0))
    assert not loop.controller.held and note is None
