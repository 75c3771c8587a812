"""QoS profiles of the interface contract, per run mode (msg_docs/interfaces.md)."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.vocabulary import LOCKSTEP

# Lockstep: state, commands and /clock reliable and keep-all, so a reader that falls
# behind (the supervisor on a loaded machine, the recorder closing a file) slows the
# lockstep down instead of losing samples. rclpy's own /clock subscription is
# best-effort, depth 1, which this profile serves without blocking.
STREAM = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Realtime and drivers modes: nothing waits for a reader. The writers keep the last
# STREAM_DEPTH samples for reliable readers that fall behind (the supervisor, the
# recorder); the loop's own readers (the controller's states, the plant's commands)
# keep only the newest sample, so each answer is to the current state, never to a
# backlog (with keep-all, a 1 kHz run once answered states 3.6 s old).
STREAM_DEPTH = 1000


def _keep_last(depth: int, reliability=ReliabilityPolicy.RELIABLE,
               durability=DurabilityPolicy.VOLATILE) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


REALTIME_STREAM = _keep_last(STREAM_DEPTH)
LATEST_SAMPLE = _keep_last(1)

def stream(mode: str) -> QoSProfile:
    """The state and command streams' profile for publishers and watchers in `mode`."""
    return STREAM if mode == LOCKSTEP else REALTIME_STREAM


def loop_input(mode: str) -> QoSProfile:
    """The profile of the loop's own inputs in `mode`: every sample in lockstep, the
    latest otherwise."""
    return STREAM if mode == LOCKSTEP else LATEST_SAMPLE


# Watching a stream (not part of the loop): the newest sample, best effort, so a slow
# watcher is never waited for; it matches the reliable publishers of STREAM.
LATEST = _keep_last(1, reliability=ReliabilityPolicy.BEST_EFFORT)
# Phase, supervisor mode, mission summary: the last value reaches late joiners.
LATCHED = _keep_last(1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS = _keep_last(10)

def for_topic(topic: str) -> QoSProfile:
    """The profile the contract offers on one of its topics."""
    from . import names
    return {names.STATE: STREAM, names.COMMAND: STREAM, names.CLOCK: STREAM,
            names.TELEMETRY: STREAM,
            names.DIAGNOSTICS: DIAGNOSTICS, names.PHASE: LATCHED, names.SUPERVISOR_MODE: LATCHED,
            names.SUMMARY: LATCHED}[topic]


def to_rosbags(profile: QoSProfile):
    """An rclpy QoS profile as rosbags records it in a bag's metadata."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def duration(d):
        ns = d.nanoseconds
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)
    return Qos(QosHistory(profile.history.value), profile.depth,
               QosReliability(profile.reliability.value), QosDurability(profile.durability.value),
               duration(profile.deadline), duration(profile.lifespan),
               QosLiveliness(profile.liveliness.value), duration(profile.liveliness_lease_duration),
               profile.avoid_ros_namespace_conventions)
