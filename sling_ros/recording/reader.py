"""A recorded run read back from its bag: the mission kept in the bag's custom
data, the state stream decoded by the contract's one decoder (`ros.convert`), the
stamp of the first command, the supervisor's last summary and its telemetry. A
bag a killed recorder left is completed first (`bag.recover`)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import yaml

from ..core.config import Mission, mission_from_dict, read_yaml
from ..core.errors import SlingError
from ..core.supervision import Sample
from .bag import MISSION_KEY, TYPESTORE, Recovery, RecordingError, recover


class BagError(SlingError):
    """A bag that cannot be read as a sling run."""


class RecordedRun(NamedTuple):
    mission: Mission
    states: list[Sample]  # in stamp order, one per stamp (a re-offered state once)
    first_command_ns: int | None  # stamp of the earliest command: the state it answers
    summary: dict | None  # the supervisor's last mission summary
    bad_states: int  # state messages the contract's decoder refused
    recovery: Recovery  # what had to be completed before it could be read
    telemetry: list[tuple[int, dict[str, float]]]  # (stamp ns, fields), in stamp order
    commands: dict[int, tuple[float, float]]  # stamp of the state answered -> (torque, rate)
    received: dict[int, int]  # state stamp -> when the recorder first received it (ns)
    modes: list[tuple[int, str]]  # the supervisor's mode messages: (received ns, mode)
    watchdog_s: list[float]  # the simulator's clock (s) each time its command watchdog fired


def read_run(bag: Path) -> RecordedRun:
    """Read the sling run recorded in the rosbag2 bag directory `bag`.

    Raises
    ------
    BagError
        No bag, a bag without a sling mission, or a file rosbags cannot read.
    """
    from rosbags.highlevel import AnyReader

    from ..ros import convert, names
    from ..nodes import SIM
    state_topic, command_topic, summary_topic, telemetry_topic, mode_topic = ("/" + t for t in (
        names.STATE, names.COMMAND, names.SUMMARY, names.TELEMETRY, names.SUPERVISOR_MODE))
    try:
        recovery = recover(bag)
    except RecordingError as exc:
        raise BagError(str(exc)) from None
    try:
        with AnyReader([bag], default_typestore=TYPESTORE) as reader:
            info = yaml.safe_load((bag / "metadata.yaml").read_text())
            custom = info.get("rosbag2_bagfile_information", {}).get("custom_data") or {}
            if MISSION_KEY not in custom:
                raise BagError(f"{bag}: the bag holds no sling mission (custom_data "
                               f"{MISSION_KEY!r}); was it written by sling_recorder?")
            mission = mission_from_dict(read_yaml(custom[MISSION_KEY]))
            wanted = [c for c in reader.connections if c.topic in (
                state_topic, command_topic, summary_topic, telemetry_topic, mode_topic,
                names.DIAGNOSTICS)]
            states, telemetry, summary, first_command, bad = {}, {}, None, None, 0
            commands, received, modes, watchdog, fired = {}, {}, [], [], 0
            for conn, t_ns, raw in reader.messages(connections=wanted):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic == summary_topic:
                    summary = json.loads(msg.data)
                elif conn.topic == telemetry_topic:
                    ns, fields = convert.telemetry_from_message(msg)
                    telemetry[ns] = fields
                elif conn.topic == mode_topic:
                    modes.append((t_ns, msg.data))
                elif conn.topic == names.DIAGNOSTICS:
                    for status in msg.status:
                        values = {kv.key: kv.value for kv in status.values}
                        count = values.get(names.WATCHDOG_EVENTS_KEY)
                        if status.name == SIM.name and count is not None and int(count) > fired:
                            fired = int(count)
                            watchdog.append(float(values.get(names.SIM_TIME_KEY, "nan")))
                elif conn.topic == command_topic:
                    try:
                        ns, torque, rate = convert.command_from_message(msg)
                    except convert.MessageError:
                        continue
                    first_command = ns if first_command is None else min(first_command, ns)
                    commands.setdefault(ns, (torque, rate))
                else:
                    try:
                        sample = convert.state_from_message(msg)
                    except convert.MessageError:
                        bad += 1
                        continue
                    states.setdefault(sample.stamp_ns, sample)
                    received.setdefault(sample.stamp_ns, t_ns)
    except SlingError:
        raise
    except Exception as exc:  # rosbags raises its own errors for truncated or foreign files
        raise BagError(f"{bag}: cannot read the bag: {exc}") from None
    return RecordedRun(mission, [states[k] for k in sorted(states)], first_command, summary, bad,
                       recovery, sorted(telemetry.items()), commands, received, modes, watchdog)
