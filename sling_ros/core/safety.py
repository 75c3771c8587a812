"""The safety envelope and the timing of the loop, judged from measured states alone
(msg_docs/interfaces.md, Safety): the limits a mission's own offline prediction
sets by default, a latched trip naming the first violation, the state->command
latency with deadline misses and a silent controller, and the mission's outcome.
The supervisor node and `sling run` are thin adapters over this.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from .dynamics import SlingState
from .phases import MissionSetup
from .vocabulary import (OUTCOME_ABORTED, OUTCOME_COMPLETE, OUTCOME_DEGRADED, OUTCOME_FAILED,
                         OUTCOME_TRIPPED, PROTECTION_OK, PROTECTION_TRIP, PROTECTION_WARN)

# Default limits: these multiples of the offline prediction's peaks.
TENSION_TRIP_MARGIN = 1.25
TENSION_WARN_MARGIN = 1.1
HUB_RATE_MARGIN = 1.1
TETHER_ANGLE_MARGIN = 1.1
TRACKING_ERROR = 0.1  # of the prediction's scales (peak hub rate, final length)
WINCH_STOPPED = 1e-3  # of the prediction's peak winch rate: the winch counts as stopped
HUB_HELD = 0.01  # relative change of the hub rate a safe hold allows
SLACK_SIGMAS = 5.0  # a noisy load cell's slack: this many sd of its filtered noise (Protection)


class Prediction:
    """The mission's offline closed-loop run (`simulate`), as the envelope's reference:
    its peaks, and the hub rate and tether length it predicts a given time into a phase.
    Its commands act command_delay periods late, as the mission declares its rig's do:
    run at once, a loop that leads a 2-period delay that is not there slackens the
    Fig. 2 tether at 49 s, and an envelope around those 49 s trips the rig at 138 s."""

    def __init__(self, setup: MissionSetup):
        from .simulate import Disturbance, simulate  # (the supervisor's only offline run)
        run = simulate(setup, disturbance=Disturbance(delay=setup.mission.command_delay))
        s = run.series
        self.peak_tension = float(np.max(s["tension"]))
        self.peak_hub_rate = float(np.max(s["theta_dot"]))
        self.lowest_hub_rate = float(np.min(s["theta_dot"]))
        self.peak_tether_angle = float(np.max(np.abs(s["phi"])))
        self.peak_winch_rate = float(np.max(np.abs(s["length_rate"])))
        self.final_length = setup.mission.final_length
        self._starts = dict(run.transitions)
        self._t, self._rate, self._length = s["t"], s["theta_dot"], s["length"]
        self._tension = s["tension"]

    def winch_stopped(self, s: SlingState) -> bool:
        """The winch is still, to WINCH_STOPPED of the mission's peak winch rate."""
        return abs(s.length_rate) <= WINCH_STOPPED * self.peak_winch_rate

    def not_held(self, states: list[SlingState]) -> str | None:
        """Why consecutive measured states do not show the sling held (None: they do):
        the winch stopped in each, the hub rate within HUB_HELD of the first's."""
        if not states:
            return "no state measured"
        moving = [s for s in states if not self.winch_stopped(s)]
        if moving:
            return f"the winch still turns: {moving[-1].length_rate:.6g} m/s"
        first = states[0].theta_dot
        worst = max(states, key=lambda s: abs(s.theta_dot - first)).theta_dot
        if abs(worst - first) > HUB_HELD * abs(first):  # the state that broke the hold named
            return (f"the hub rate is not held: from {first:.6g} to {worst:.6g} rad/s "
                    f"(beyond {100 * HUB_HELD:g} %)")
        return None

    def reference(self, phase: str, tau: float) -> tuple[float, float] | None:
        """The predicted (hub rate rad/s, tether length m) `tau` s into `phase` (after
        its end: its final state); None for a phase the prediction never entered
        (aborted)."""
        t = self._starts.get(phase)
        if t is None:
            return None
        return (float(np.interp(t + tau, self._t, self._rate)),
                float(np.interp(t + tau, self._t, self._length)))

    def tension(self, phase: str, tau: float) -> float | None:
        """The predicted tension (N) `tau` s into `phase`; None as for `reference`."""
        t = self._starts.get(phase)
        return None if t is None else float(np.interp(t + tau, self._t, self._tension))

    def tracking_error(self, phase: str, tau: float, s: SlingState) -> float:
        """max(|hub rate error| / peak hub rate, |length error| / final length) against
        the prediction `tau` s into `phase`; 0 where there is nothing to track."""
        ref = self.reference(phase, tau)
        if ref is None:
            return 0.0
        return max(abs(s.theta_dot - ref[0]) / max(abs(self.peak_hub_rate), 1e-12),
                   abs(s.length - ref[1]) / self.final_length)


# The limits a user may set (the supervisor's parameters of these names); the rest derived.
LIMITS = ("tension_warn", "tension_trip", "tension_filter_time", "load_cell_noise",
          "max_hub_rate", "max_tether_angle", "max_tracking_error")


@dataclass(frozen=True)
class Envelope:
    """Limits on the measured state. Tension is judged low-pass filtered (time
    constant `tension_filter_time`, s), read through a load cell of white noise
    `load_cell_noise` (N, sd of one sample); a hub rate below `min_hub_rate` is a
    reversal."""

    tension_warn: float  # N
    tension_trip: float  # N
    tension_filter_time: float  # s
    load_cell_noise: float  # N
    max_hub_rate: float  # rad/s
    min_hub_rate: float  # rad/s
    max_tether_angle: float  # rad, |phi|
    max_tracking_error: float  # fraction of the prediction's scales

    @classmethod
    def around(cls, p: Prediction, **given: float | None) -> "Envelope":
        """Limits given (None: not given) or derived from the prediction: tension trip
        and warning at 1.25 and 1.1 x its peak, hub rate and tether angle at 1.1 x
        theirs, tracking error 0.1, a reversal when it keeps the hub turning forward."""
        derived = dict(tension_warn=TENSION_WARN_MARGIN * p.peak_tension,
                       tension_trip=TENSION_TRIP_MARGIN * p.peak_tension, tension_filter_time=0.0,
                       load_cell_noise=0.0,
                       max_hub_rate=HUB_RATE_MARGIN * p.peak_hub_rate,
                       min_hub_rate=0.0 if p.lowest_hub_rate > 0.0 else -math.inf,
                       max_tether_angle=TETHER_ANGLE_MARGIN * p.peak_tether_angle,
                       max_tracking_error=TRACKING_ERROR)
        unknown = set(given) - set(LIMITS)
        if unknown:
            raise TypeError(f"unknown limits: {sorted(unknown)}")
        return cls(**{k: v if given.get(k) is None else given[k] for k, v in derived.items()})

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class Protection:
    """The envelope on each measured sample: WARN above the tension warning, and a
    trip, latched until `reset`, on the first violation (named in `reason`). The
    low-pass filter keeps a single noisy tension sample from tripping.

    Slack: a taut tether pulls, a slack one reads 0 plus the load cell's noise. The
    filtered tension counts as slack when it is both within k = SLACK_SIGMAS sd of
    its noise above 0 and more than k sd below the least a taut tether may pull:
    the prediction's tension (0 where there is none to compare with) / 1.25, as it
    may pull 1.25 x before it trips. That is, below min(k sd, predicted / 1.25 -
    k sd). A noise-free cell (sd 0) is slack below 0. Where the prediction pulls
    less than 2.5 k sd the cell cannot tell slack from taut, and a reading trips
    only k sd below that least: on a taut tether, one noise draw in 3.5 million."""

    def __init__(self, envelope: Envelope, prediction: Prediction | None = None):
        self.envelope = envelope
        self.prediction = prediction
        self.filtered: float | None = None
        self.filtered_noise = envelope.load_cell_noise  # N: sd of the filtered tension's noise
        self.peak_filtered = -math.inf
        self.tripped_at: float | None = None
        self.reason: str | None = None  # the violation that tripped
        self._last_t: float | None = None

    def update(self, t: float, s: SlingState, tension: float,
               tracking: tuple[str, float] | None = None) -> str | None:
        """Feed one sample: time (s), state, tension (N) and, to check the tracking,
        (phase, time into it on the schedule's clock). Return the violation that
        tripped now, if one did."""
        if math.isfinite(tension):
            tc, sd = self.envelope.tension_filter_time, self.envelope.load_cell_noise
            if self.filtered is None or tc == 0.0:
                self.filtered = tension
            else:  # the filter's noise variance follows it from the first sample's sd^2
                a = 1.0 - math.exp(-max(0.0, t - self._last_t) / tc)
                self.filtered += a * (tension - self.filtered)
                self.filtered_noise = math.hypot((1.0 - a) * self.filtered_noise, a * sd)
            self._last_t = t
            self.peak_filtered = max(self.peak_filtered, self.filtered)
        if self.tripped_at is not None:
            return None
        reason = self.violation(s, tracking)
        if reason is not None:
            self.trip(t, reason)
        return reason

    def trip(self, t: float, reason: str) -> None:
        """Latch a trip at `t` (s) for `reason` (a violation found here or elsewhere)."""
        if self.tripped_at is None:
            self.tripped_at, self.reason = t, reason

    def slack_below(self, tracking: tuple[str, float] | None) -> float:
        """The filtered tension (N) below which the tether counts as slack."""
        predicted = None
        if tracking is not None and self.prediction is not None:
            predicted = self.prediction.tension(*tracking)
        margin = SLACK_SIGMAS * self.filtered_noise
        return min(margin, (predicted or 0.0) / TENSION_TRIP_MARGIN - margin)

    def violation(self, s: SlingState, tracking: tuple[str, float] | None) -> str | None:
        e, f = self.envelope, self.filtered
        if f is not None and f >= e.tension_trip:
            return f"tension {f:.6g} N >= trip {e.tension_trip:.6g} N"
        slack = self.slack_below(tracking)
        if f is not None and f < slack:
            return f"slack tether: tension {f:.6g} N < {slack:.6g} N" + (
                f" (the load cell's noise: {self.filtered_noise:.3g} N sd filtered)"
                if self.filtered_noise else "")
        if s.theta_dot > e.max_hub_rate:
            return f"hub rate {s.theta_dot:.6g} rad/s > max_hub_rate {e.max_hub_rate:.6g} rad/s"
        if s.theta_dot < e.min_hub_rate:
            return f"hub reversal: hub rate {s.theta_dot:.6g} rad/s < {e.min_hub_rate:.6g} rad/s"
        if abs(s.phi) > e.max_tether_angle:
            return (f"tether angle {s.phi:.6g} rad beyond max_tether_angle "
                    f"{e.max_tether_angle:.6g} rad")
        if tracking is not None and self.prediction is not None:
            err = self.prediction.tracking_error(*tracking, s)
            if err > e.max_tracking_error:
                return (f"tracking error {err:.3g} of the offline prediction > "
                        f"max_tracking_error {e.max_tracking_error:.3g}")
        return None

    @property
    def level(self) -> str:
        if self.tripped_at is not None:
            return PROTECTION_TRIP
        if self.filtered is not None and self.filtered >= self.envelope.tension_warn:
            return PROTECTION_WARN
        return PROTECTION_OK

    def reset(self) -> None:
        self.tripped_at = self.reason = None


class LatencyHistogram:
    """Latencies in constant memory: log-spaced bins (20 a decade, 1 us to 1000 s), so
    percentiles are good to 12 %; the maximum is exact."""

    EDGES = np.logspace(-6, 3, 9 * 20 + 1)

    def __init__(self):
        self.counts = np.zeros(len(self.EDGES) + 1, dtype=np.int64)
        self.n = 0
        self.max = math.nan

    def add(self, latency: float) -> None:
        self.counts[int(np.searchsorted(self.EDGES, latency))] += 1
        self.n += 1
        self.max = latency if math.isnan(self.max) else max(self.max, latency)

    def percentile(self, q: float) -> float:
        """The q-th percentile (s): the upper edge of the bin it falls in."""
        if self.n == 0:
            return math.nan
        i = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.n))
        return min(float(self.EDGES[i]), self.max) if i < len(self.EDGES) else self.max


class CommandTiming:
    """State->command timing as one observer sees it, on its wall clock (s).

    A state is new the first time its stamp is seen (the simulator's re-offers do
    not count). A command answers its state and every earlier one. Latency: from
    a state's arrival to its answer's (0 when the answer arrives first). A miss: a state answered later than
    `deadline`, or never (a newer state was answered instead). The controller is
    silent while the oldest unanswered state has waited longer than `timeout`.
    """

    def __init__(self, deadline: float = math.inf, timeout: float = math.inf,
                 keep: int = 10_000):
        self.deadline, self.timeout = deadline, timeout
        self.latency = LatencyHistogram()
        self.last_latency: float | None = None  # s: of the newest state answered
        self.states = self.misses = 0
        self.last_stamp = -1  # ns: the newest state seen
        self._answered = -1  # ns: the newest state answered
        self._pending: deque[tuple[int, float]] = deque(maxlen=keep)  # (stamp ns, arrival)

    def state(self, stamp_ns: int, wall: float) -> bool:
        """A state arrived; whether it is new."""
        if stamp_ns <= self.last_stamp:
            return False
        self.last_stamp = stamp_ns
        self.states += 1
        if stamp_ns <= self._answered:  # its answer came first (separate streams): on time
            self.latency.add(0.0)
            self.last_latency = 0.0
        else:
            self._pending.append((stamp_ns, wall))
        return True

    def command(self, stamp_ns: int, wall: float) -> float | None:
        """A command answering the state stamped `stamp_ns` arrived; its latency (s),
        or None if it answers no pending state."""
        if stamp_ns <= self._answered:
            return None
        self._answered = stamp_ns
        latency = None
        while self._pending and self._pending[0][0] <= stamp_ns:
            stamp, arrived = self._pending.popleft()
            if stamp == stamp_ns:
                latency = wall - arrived
            else:
                self.misses += 1  # never answered: a newer state was
        if latency is not None:
            self.latency.add(latency)
            self.last_latency = latency
            self.misses += latency > self.deadline
        return latency

    def excuse(self, wall: float) -> None:
        """The observer itself did not run until `wall` (OwnStall): its pending states
        count as arrived then, so its own gap is not taken for a silent controller."""
        self._pending = deque(((stamp, max(arrived, wall)) for stamp, arrived in self._pending),
                              maxlen=self._pending.maxlen)

    def silent_for(self, wall: float) -> float:
        """How long (s) the oldest unanswered state has waited (0 if none)."""
        return wall - self._pending[0][1] if self._pending else 0.0

    def silent(self, wall: float) -> bool:
        return self.silent_for(wall) > self.timeout

    @property
    def miss_fraction(self) -> float:
        return self.misses / self.states if self.states else 0.0

    def stats(self) -> dict[str, float]:
        """Counts and latency percentiles (ms) for a summary or diagnostics."""
        h = self.latency
        return {"states": self.states, "answered": h.n, "deadline_misses": self.misses,
                "deadline_miss_fraction": self.miss_fraction,
                "command_deadline_ms": 1e3 * self.deadline,
                "latency_p50_ms": 1e3 * h.percentile(50), "latency_p99_ms": 1e3 * h.percentile(99),
                "latency_max_ms": 1e3 * h.max}


class OwnStall:
    """Gaps in a node's own activity (its timer ticks and callbacks, wall s). Beyond
    `limit` the node itself did not run (stopped, starved), and what it missed of the
    others meanwhile says nothing about them."""

    def __init__(self, limit: float):
        self.limit = limit
        self._last: float | None = None

    def beat(self, wall: float) -> float:
        """The node runs at `wall`: the gap (s) since it last did if beyond the limit,
        else 0."""
        gap = 0.0 if self._last is None else wall - self._last
        self._last = wall if self._last is None else max(self._last, wall)
        return gap if gap > self.limit else 0.0


def outcome(ended: bool, tripped: bool, aborted: bool, lost: bool,
            violations: list[str]) -> str:
    """The mission's outcome (msg_docs/interfaces.md): `failed` when a node or the
    plant was lost, `aborted`, `tripped` while a trip is latched, `complete` when the
    end state was reached with no violation, else `degraded` (the violations listed
    beside it). None: the mission goes on."""
    if lost:
        return OUTCOME_FAILED
    if aborted:
        return OUTCOME_ABORTED
    if tripped:
        return OUTCOME_TRIPPED
    if ended:
        return OUTCOME_DEGRADED if violations else OUTCOME_COMPLETE
    return None
