"""QoS profiles of the interface contract."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# State, commands and /clock: reliable and keep-all, so a reader that falls behind
# (the supervisor on a loaded machine, the recorder closing a file) slows the
# lockstep down instead of losing samples. rclpy's own /clock subscription is
# best-effort, depth 1, which this profile serves without blocking.
STREAM = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Watching a stream (not part of the loop): the newest sample, best effort, so a slow
# watcher is never waited for; it matches the reliable publishers of STREAM.
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
# Phase, supervisor mode, mission summary: the last value reaches late joiners.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def for_topic(topic: str) -> QoSProfile:
    """The profile the contract offers on one of its topics."""
    from . import names
    return {names.STATE: STREAM, names.COMMAND: STREAM, names.CLOCK: STREAM,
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
