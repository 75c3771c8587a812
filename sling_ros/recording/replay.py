"""A recorded run's states fed to the controller again (`sling replay`), its
commands compared with the recorded ones sample by sample: a controller change
checked against a hardware run, or a run checked against the controller that
drove it.

The states are answered in stamp order from the one the first recorded command
answers, by the control node's own loop (`core.controller.StateAnswerer`), with
the supervisor's mode messages heard as the recorder received them, interleaved
with the states by receive time. (A hold whose message reached the controller
and the recorder in a different order shows as a difference at that state.)
No rclpy here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..core.config import Mission
from ..core.controller import MissionController, StateAnswerer
from ..core.phases import Resolution, prepare
from ..core.timebase import nanoseconds
from ..nodes import COMMAND_TIMEOUT, LENGTH_RESOLUTION, RATE_RESOLUTION, REAL_TIME_FACTOR
from .reader import RecordedRun

CHANNELS = (("torque", "N m"), ("winch_rate", "m/s"))


@dataclass(frozen=True)
class ControllerSettings:
    """The controller's own parameters (nodes.CONTROLLER) that shape its commands."""
    stall_gap: float  # s of sim time between answered states after which it holds
    length_resolution: float = 0.0
    rate_resolution: float = 0.0

    @classmethod
    def of(cls, mission: Mission, params: dict) -> ControllerSettings:
        """From the controller's parameters as `sling run` gave them (its block of
        the run's params.yaml; {}: the defaults), as the node derives its stall gap."""
        timeout = params.get(COMMAND_TIMEOUT.name)
        gap = (timeout * params.get(REAL_TIME_FACTOR.name, 1.0) if timeout
               else 3.0 * mission.control_period)
        return cls(gap, params.get(LENGTH_RESOLUTION.name, 0.0),
                   params.get(RATE_RESOLUTION.name, 0.0))


def in_process(mission: Mission, settings: ControllerSettings) -> StateAnswerer:
    """The control node's loop in this process."""
    resolution = Resolution(settings.length_resolution, settings.rate_resolution)
    return StateAnswerer(MissionController(prepare(mission), resolution),
                         nanoseconds(settings.stall_gap))


def replay(run: RecordedRun, loop, tolerance: float) -> dict:
    """Feed `run`'s states to `loop` (`hear_mode(mode)` and `answer(sample)` as
    `core.controller.StateAnswerer` has them: `in_process`, or the controller node
    through ROS, `launcher.replay`); compare its commands with `run`'s. A difference
    counts beyond `tolerance` times the channel's peak |recorded command|. Returns
    per channel the largest difference (absolute and relative to that peak), where
    it is, the RMS, and how many are beyond; the states the recording left
    unanswered, and those it answered that the replay refuses."""
    start = run.first_command_ns
    modes = iter(run.modes)
    pending = next(modes, None)
    rows = []  # (t, stamp, recorded, replayed) per compared state
    unanswered_then = refused = 0
    for sample in run.states:
        if start is None or sample.stamp_ns < start:
            continue
        while pending is not None and pending[0] <= run.received[sample.stamp_ns]:
            loop.hear_mode(pending[1])
            pending = next(modes, None)
        cmd, _ = loop.answer(sample)
        recorded = run.commands.get(sample.stamp_ns)
        if recorded is None:
            unanswered_then += 1  # a command lost (realtime), or the run's last state
        elif cmd is None:
            refused += 1
        else:
            rows.append((sample.t, sample.stamp_ns, recorded, (cmd.torque, cmd.winch_rate)))
    channels = {}
    for i, (name, unit) in enumerate(CHANNELS):
        scale = max((abs(r[2][i]) for r in rows), default=0.0)
        diffs = [r[3][i] - r[2][i] for r in rows]
        worst = max(range(len(rows)), key=lambda k: abs(diffs[k]), default=None)
        if worst is not None and diffs[worst] == 0.0:
            worst = None  # no difference anywhere: no place to name
        limit = tolerance * scale
        channels[name] = {
            "unit": unit, "peak_recorded": scale,
            "max_abs_difference": abs(diffs[worst]) if worst is not None else 0.0,
            "max_rel_difference": (abs(diffs[worst]) / scale if scale else math.inf)
            if worst is not None else 0.0,
            "at_t_s": rows[worst][0] if worst is not None else None,
            "recorded_there": rows[worst][2][i] if worst is not None else None,
            "replayed_there": rows[worst][3][i] if worst is not None else None,
            "rms_difference": math.sqrt(sum(d * d for d in diffs) / len(diffs)) if diffs else 0.0,
            "beyond_tolerance": int(sum(abs(d) > limit for d in diffs)),
        }
    beyond = sum(c["beyond_tolerance"] for c in channels.values())
    return {"compared": len(rows), "tolerance": tolerance,
            "unanswered_in_recording": unanswered_then, "refused_in_replay": refused,
            "channels": channels,
            "within_tolerance": bool(rows) and beyond == 0 and refused == 0}
