"""The safety envelope, the loop's timing and the outcome (core.safety), on the
missions' own offline runs and on hand-made faults."""
import math
from collections import deque

import numpy as np
import pytest

from sling_ros.core.controller import SafeHold
from sling_ros.core.dynamics import SlingState
from sling_ros.core.phases import PhaseSequence, prepare
from sling_ros.core.plant import Plant, state_after
from sling_ros.core.simulate import Disturbance, simulate, state_at
from sling_ros.core.safety import (SLACK_SIGMAS, CommandTiming, Envelope, LatencyHistogram,
                                   OwnStall, Prediction, Protection, outcome)
from tests.conftest import SHIPPED, closed_loop, mission

STATE = SlingState(0.0, 3.0, 1.0, 0.0, 0.5, 0.0)  # theta, rate, phi, phi_dot, length, rate


def protection(name="lab_ideal", **given):
    p = Prediction(prepare(mission(name)))
    return Protection(Envelope.around(p, **given), p), p


def test_the_envelope_of_a_rig_with_a_declared_delay_holds_its_run():
    """A rig whose commands act 2 periods late (command_delay: 2, the hub observer on,
    the damped law on the Fig. 2 sling): the prediction runs that delay too, so the
    envelope is the whole mission's, and the rig's own run (the delay in its plant)
    stays inside it. (Without the delay the prediction went slack at 49 s: a 3.4 kN
    peak, a trip at 4.3 kN.)"""
    ms = mission("paper_fig2", deploy_law="damped", command_delay=2, torque_observer_gain=0.25)
    p = Prediction(prepare(ms))
    rig = simulate(ms, disturbance=Disturbance(delay=2))
    assert rig.summary["completed"]
    assert p.peak_tension == pytest.approx(rig.summary["peak_tension_N"], rel=1e-12)
    prot = Protection(Envelope.around(p))
    s = rig.series
    for k in range(len(s["t"])):
        assert prot.update(s["t"][k], state_at(s, k), s["tension"][k]) is None, k


@pytest.mark.parametrize("name", SHIPPED)
def test_the_default_envelope_holds_each_mission_s_own_offline_run(name):
    """Limits derived from the prediction must not trip on the run they predict,
    tracking included: a false trip would stop every lockstep mission."""
    prot = _judged(name, lambda k, t, f: f)
    assert prot.tripped_at is None, (prot.tripped_at, prot.reason)
    assert prot.level == "ok"


def test_the_default_limits_are_the_prediction_s_peaks_with_margins():
    prot, p = protection()
    e = prot.envelope
    assert e.tension_trip == 1.25 * p.peak_tension and e.tension_warn == 1.1 * p.peak_tension
    assert e.max_hub_rate == 1.1 * p.peak_hub_rate == pytest.approx(6.6)
    assert e.max_tether_angle == 1.1 * p.peak_tether_angle
    assert e.min_hub_rate == 0.0 and e.max_tracking_error == 0.1
    given = Envelope.around(p, tension_trip=math.inf, max_hub_rate=None)
    assert given.tension_trip == math.inf and given.max_hub_rate == e.max_hub_rate
    with pytest.raises(TypeError, match="min_hub_rate"):
        Envelope.around(p, min_hub_rate=-1.0)  # derived only


@pytest.mark.parametrize("change, named", [
    (dict(tension=10.0), "tension 10 N >= trip"),
    (dict(tension=-0.5), "slack tether"),
    (dict(theta_dot=7.0), "hub rate 7 rad/s > max_hub_rate"),
    (dict(theta_dot=-0.1), "hub reversal"),
    (dict(phi=-6.77), "tether angle -6.77 rad beyond max_tether_angle"),  # wrapped: -388 deg
])
def test_each_violation_trips_latched_and_named(change, named):
    prot, _ = protection()
    tension = change.pop("tension", 1.0)
    state = STATE._replace(**change)
    assert prot.update(0.0, STATE, 1.0) is None and prot.level == "ok"
    reason = prot.update(0.01, state, tension)
    assert reason.startswith(named) and prot.reason == reason and prot.level == "trip"
    assert prot.update(0.02, STATE, 1.0) is None and prot.level == "trip"  # latched
    prot.reset()
    assert prot.level == "ok" and prot.reason is None


def test_tracking_error_trips_against_the_prediction():
    """2.5 s into the lab mission's deployment the prediction has reeled ~0.4 m;
    a tether still at its start length is far off the prediction."""
    prot, p = protection()
    setup = prepare(mission("lab_ideal"))
    start = setup.initial.state
    assert p.tracking_error("deployment", 0.0, start) < 1e-3
    reason = prot.update(3.0, start._replace(length=start.length), 1.0, ("deployment", 2.5))
    assert reason.startswith("tracking error") and "max_tracking_error 0.1" in reason
    assert p.tracking_error("aborted", 1.0, start) == 0.0  # never predicted: not tracked


def test_the_tension_filter_keeps_a_single_spike_from_tripping():
    prot, p = protection(tension_filter_time=1.0, tension_trip=80.0, tension_warn=50.0)
    assert prot.update(0.0, STATE, 10.0) is None
    assert prot.update(0.1, STATE, 500.0) is None and prot.level == "warn"  # filtered ~57 N
    assert prot.filtered == pytest.approx(10 + (1 - math.exp(-0.1)) * 490)
    assert prot.update(0.2, STATE, math.nan) is None  # a NaN sample is ignored
    reasons = [prot.update(0.1 * k, STATE, 100.0) for k in range(3, 80)]
    tripped = [r for r in reasons if r is not None]
    assert len(tripped) == 1 and tripped[0].startswith("tension")  # once: latched
    assert prot.level == "trip"


def test_command_timing_latency_misses_and_a_silent_controller():
    timing = CommandTiming(deadline=0.010, timeout=0.030)
    ns = 10_000_000  # 10 ms between stamps
    assert timing.state(0, 0.000) and not timing.state(0, 0.250)  # a re-offer is not new
    assert timing.command(0, 0.002) == pytest.approx(0.002)
    timing.state(ns, 0.010)
    timing.state(2 * ns, 0.020)  # the controller answers only the newest: one never answered
    assert timing.command(2 * ns, 0.035) == pytest.approx(0.015)  # and that one late
    assert timing.command(2 * ns, 0.036) is None  # answered already
    assert timing.misses == 2 and timing.states == 3 and timing.miss_fraction == 2 / 3
    timing.state(3 * ns, 0.040)
    assert not timing.silent(0.069) and timing.silent(0.071)
    assert timing.silent_for(0.071) == pytest.approx(0.031)
    timing.command(3 * ns, 0.072)
    assert timing.silent_for(0.1) == 0.0
    assert timing.command(4 * ns, 0.080) is None  # the answer before its state, here
    assert timing.state(4 * ns, 0.081) and not timing.silent(1.0)
    assert timing.misses == 3 and timing.states == 5  # the silent one was late too
    stats = timing.stats()
    assert stats["answered"] == 4 and stats["latency_max_ms"] == pytest.approx(32.0)
    assert 2.0 <= stats["latency_p50_ms"] <= 2.0 * 10 ** 0.05 * 1.0001  # of 0, 2, 15, 32 ms


def test_latency_percentiles_are_within_a_bin_of_the_truth():
    h = LatencyHistogram()
    values = [1e-3 * (1 + k / 100) for k in range(1000)]  # 1 .. 11 ms, uniform
    for v in values:
        h.add(v)
    for q in (50, 99):
        true = sorted(values)[int(q / 100 * len(values)) - 1]
        assert true <= h.percentile(q) <= true * 10 ** 0.05 * 1.0001
    assert h.max == max(values) and h.percentile(100) == max(values)
    assert math.isnan(LatencyHistogram().percentile(50))


@pytest.mark.parametrize("args, want", [
    ((True, False, False, False, []), "complete"),
    ((True, False, False, False, ["trip reset"]), "degraded"),
    ((False, True, False, False, ["trip"]), "tripped"),
    ((True, True, True, False, []), "aborted"),
    ((True, False, False, True, []), "failed"),
    ((False, False, False, False, []), None),
])
def test_outcome(args, want):
    assert outcome(*args) == want


def test_a_hold_is_recognised_from_measured_states_only_when_it_holds():
    p = Prediction(prepare(mission("lab_ideal")))
    held = [STATE._replace(theta_dot=3.0 * (1 + 1e-4 * k)) for k in range(20)]
    assert p.not_held(held) is None
    assert p.not_held([]) == "no state measured"
    assert p.not_held(held + [STATE._replace(length_rate=0.05)]).startswith("the winch still turns")
    runaway = [STATE._replace(theta_dot=3.0 + 0.1 * k) for k in range(20)]
    assert p.not_held(runaway) == "the hub rate is not held: from 3 to 4.9 rad/s (beyond 1 %)"
    # a swing that comes back: the state that broke the hold is named, not the last
    swing = held[:10] + [STATE._replace(theta_dot=3.2)] + held[:10]
    assert p.not_held(swing) == "the hub rate is not held: from 3 to 3.2 rad/s (beyond 1 %)"


@pytest.mark.parametrize("delay", [0, 1, 2, 3])
def test_the_safe_hold_holds_a_light_hub_when_commands_act_sooner_or_later_than_assumed(delay):
    """The drive node's hold on the tabletop rig, mid-deployment: each command is
    aimed at the state the command sent before it leads to in a period (CiA-402
    applies a command at the next SYNC), and acts `delay` periods after the state
    it answers. A deadbeat hold diverged at 0 and 2."""
    setup = prepare(mission("lab_ideal"))
    run = closed_loop("lab_ideal")
    k = int(np.searchsorted(run.series["t"], 6.0))  # mid-deployment
    start = state_at(run.series, k)
    plant, hold, dt = Plant(setup.params, start), SafeHold(setup), setup.mission.control_period
    last = hold.command(start)
    in_flight = deque([last] * delay)
    errors = []
    for _ in range(round(3.0 / dt)):
        s = plant.state
        errors.append(abs(s.theta_dot / start.theta_dot - 1.0))
        if errors[-1] > 1.0:  # diverging: stop before the plant runs away
            break
        last = hold.command(state_after(setup.params, s, dt, *last))
        in_flight.append(last)
        plant.step(dt, *in_flight.popleft())
    assert max(errors) < 0.02 and errors[-1] < 0.01


def _judged(name: str, tension, **given) -> Protection:
    """The protection, phases tracked as the supervisor tracks them, over a mission's
    own offline run read with `tension(t, true tension)` for the load cell."""
    run, setup = closed_loop(name), prepare(mission(name))
    p = Prediction(setup)
    prot, tracker, s = Protection(Envelope.around(p, **given), p), PhaseSequence(setup), run.series
    for k in range(len(s["t"])):
        state = state_at(s, k)
        ph, tau = tracker.update(s["t"][k], state)
        if prot.update(s["t"][k], state, tension(k, s["t"][k], s["tension"][k]), (ph.name, tau)):
            break
    return prot


@pytest.mark.parametrize("filter_periods", [0, 5])
def test_a_noisy_load_cell_declared_is_judged_slack_only_where_it_can_tell(filter_periods):
    """The Fig. 2 tether pulls 1.25 N at its deployment's start, under a load cell's
    noise of 1 % of the nominal 51 kN: that reading cannot tell taut from slack.
    Undeclared, the noise trips as slack there; declared, the whole taut run passes,
    and a tether that goes slack halfway (the cell then reads its noise alone) trips
    as slack at once."""
    ms, deployment = mission("paper_fig2"), closed_loop("paper_fig2").summary["phases"][1]
    sd = 0.01 * prepare(ms).plan.nominal_tension
    noise = np.random.default_rng(7).normal(0.0, sd, 20_000)
    tc = dict(tension_filter_time=filter_periods * ms.control_period)
    undeclared = _judged("paper_fig2", lambda k, t, f: f + noise[k], **tc)
    assert undeclared.reason.startswith("slack tether") and undeclared.tripped_at < 10.0
    declared = _judged("paper_fig2", lambda k, t, f: f + noise[k], load_cell_noise=sd, **tc)
    assert declared.tripped_at is None, declared.reason
    if filter_periods:  # the filtered noise's sd: from sd at the first sample to its steady value
        a = 1.0 - math.exp(-1.0 / filter_periods)
        assert declared.filtered_noise == pytest.approx(sd * math.sqrt(a / (2.0 - a)), rel=1e-9)
    assert deployment["name"] == "deployment"
    half = deployment["start_s"] + 0.5 * deployment["duration_s"]
    cut = _judged("paper_fig2", lambda k, t, f: noise[k] + (f if t < half else 0.0),
                  load_cell_noise=sd, **tc)
    assert cut.reason.startswith("slack tether"), cut.reason
    # at once, or as soon as the filter has let the tension (below nominal) decay to
    # the slack threshold, k sd of the filtered noise
    decay = tc["tension_filter_time"] * math.log(
        prepare(ms).plan.nominal_tension / (SLACK_SIGMAS * cut.filtered_noise))
    assert half <= cut.tripped_at <= half + decay + ms.control_period


def test_a_noise_free_load_cell_is_slack_below_zero_alone():
    prot, p = protection()
    assert prot.slack_below(None) == 0.0 == prot.slack_below(("deployment", 1.0))
    assert p.tension("deployment", 1.0) > 0.0 and p.tension("aborted", 1.0) is None


def test_an_observer_s_own_stall_is_not_taken_for_a_silent_controller():
    """A state pending when the observer stopped for 2 s: its own gap, seen in its
    beats, excuses the controller, which then has its full timeout again."""
    stall, timing = OwnStall(limit=0.1), CommandTiming(timeout=0.030)
    assert stall.beat(0.0) == 0.0 and stall.beat(0.05) == 0.0 and stall.beat(0.04) == 0.0
    timing.state(0, 0.051)
    assert stall.beat(2.06) == pytest.approx(2.01)  # back: the gap since its last beat
    assert stall.beat(2.07) == 0.0  # once
    timing.excuse(2.06)
    assert not timing.silent(2.08) and timing.silent(2.095)  # a timeout from its return
    assert timing.command(0, 2.07) == pytest.approx(0.01)
