"""The segmented bag writer (no ROS graph): what it writes reads back with rosbags
and, as rosbag2 Jazzy would read it, with the independent MCAP reader."""
from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from sling_ros.recording.bag import TYPESTORE, RecordingError, SegmentedBag
from tests.rosbag2_format import FormatError, check_bag, check_metadata

JointState = TYPESTORE.types["sensor_msgs/msg/JointState"]
Header = TYPESTORE.types["std_msgs/msg/Header"]
Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
STRING = TYPESTORE.types["std_msgs/msg/String"]
STATE = "/sling/joint_states"


def joint_state(k: int) -> bytes:
    msg = JointState(Header(Time(k, 0), ""), ["hub", "tether_reel"],
                     np.array([0.1 * k, 1.0 + k]), np.array([0.05, 0.5]), np.array([2.0 * k, 0.0]))
    return TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")


def new_bag(path, **kw) -> SegmentedBag:
    bag = SegmentedBag(path, custom_data={"sling.mission": "scenario: A\n"}, **kw)
    bag.add_topic(STATE, "sensor_msgs/msg/JointState")
    return bag


def read(path):
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def test_segments_read_back_in_order_as_rosbag2_reads_them(tmp_path):
    bag = new_bag(tmp_path / "bag")
    for k in range(30):
        bag.write(STATE, k * 10**9, joint_state(k))
        if k % 10 == 9:
            bag.rotate()
    bag.rotate()  # nothing new: no empty file
    bag.close()
    assert sorted(p.name for p in (tmp_path / "bag").iterdir()) == [
        "bag_0.mcap", "bag_1.mcap", "bag_2.mcap", "metadata.yaml"]
    ours = read(tmp_path / "bag")
    assert [t for _, t, _ in ours] == [k * 10**9 for k in range(30)]
    assert [m.header.stamp.sec for _, _, m in ours] == list(range(30))
    theirs = check_bag(tmp_path / "bag")
    assert [(topic, t) for topic, t, _ in theirs] == [(topic, t) for topic, t, _ in ours]
    for (_, _, a), (_, _, b) in zip(ours, theirs):  # the same values by both decoders
        assert (list(a.name), list(a.position), list(a.velocity), list(a.effort)) == (
            list(b.name), list(b.position), list(b.velocity), list(b.effort))


def test_a_topic_added_later_is_in_the_following_segments(tmp_path):
    bag = new_bag(tmp_path / "bag")
    bag.write(STATE, 1, joint_state(1))
    bag.rotate()
    bag.add_topic("/sling/phase", "std_msgs/msg/String")
    bag.write("/sling/phase", 2, TYPESTORE.serialize_cdr(STRING("deployment"), "std_msgs/msg/String"))
    bag.write(STATE, 3, joint_state(3))
    bag.close()
    assert [(topic, t) for topic, t, _ in check_bag(tmp_path / "bag")] == [
        (STATE, 1), ("/sling/phase", 2), (STATE, 3)]
    assert bag.counts == {STATE: 2, "/sling/phase": 1}


def test_an_empty_recording_is_still_a_bag(tmp_path):
    new_bag(tmp_path / "bag").close()
    assert check_bag(tmp_path / "bag") == [] and read(tmp_path / "bag") == []


def test_sqlite3_storage(tmp_path):
    bag = new_bag(tmp_path / "bag", storage="sqlite3")
    bag.write(STATE, 5, joint_state(5))
    bag.rotate()
    bag.write(STATE, 6, joint_state(6))
    bag.close()
    assert [t for _, t, _ in read(tmp_path / "bag")] == [5, 6]
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    check_metadata(info["rosbag2_bagfile_information"])
    assert info["rosbag2_bagfile_information"]["relative_file_paths"] == ["bag_0.db3", "bag_1.db3"]


def test_closed_segments_read_while_the_bag_is_still_open(tmp_path):
    """What a SIGKILL leaves: every segment handed over, none of the open one."""
    bag = new_bag(tmp_path / "bag")
    bag.write(STATE, 1, joint_state(1))
    bag.rotate()
    bag.write(STATE, 2, joint_state(2))  # the open segment
    deadline = time.monotonic() + 10.0
    while not (tmp_path / "bag" / "metadata.yaml").exists():
        assert time.monotonic() < deadline, "the first segment was never closed"
        time.sleep(0.01)
    assert [t for _, t, _ in read(tmp_path / "bag")] == [1]
    assert [t for _, t, _ in check_bag(tmp_path / "bag")] == [1]
    bag.close()
    assert [t for _, t, _ in read(tmp_path / "bag")] == [1, 2]


class Interrupt:
    """Raise KeyboardInterrupt (what SIGINT does) at the n-th call of a wrapped method."""

    def __init__(self, monkeypatch, target, name, before: bool):
        self.original, self.before = getattr(target, name), before
        self.undo = lambda: monkeypatch.setattr(target, name, self.original)
        monkeypatch.setattr(target, name, self)

    def __call__(self, *args):
        self.undo()
        if self.before:
            raise KeyboardInterrupt
        self.original(*args)
        raise KeyboardInterrupt


@pytest.mark.parametrize("where,before", [
    ("_hand_over_written", True), ("_hand_over_written", False), ("_take_index", True)])
def test_an_interrupted_rotation_loses_nothing(tmp_path, monkeypatch, where, before):
    """A SIGINT (KeyboardInterrupt) may land anywhere in `rotate`, from the recorder's
    timer: before the old segment is handed over, after it, or before the next spare
    is asked for; and a topic may be added while the spare was opening."""
    bag = new_bag(tmp_path / "bag")
    bag.write(STATE, 1, joint_state(1))
    bag._spare.result()  # opened (on the worker) before the next topic is added
    bag.add_topic("/sling/phase", "std_msgs/msg/String")  # the spare lacks it
    Interrupt(monkeypatch, bag, where, before)
    with pytest.raises(KeyboardInterrupt):
        bag.rotate()
    bag.write("/sling/phase", 2, TYPESTORE.serialize_cdr(STRING("deployment"), "std_msgs/msg/String"))
    bag.write(STATE, 3, joint_state(3))
    bag.rotate()  # the next rotation completes the interrupted one
    bag.write(STATE, 4, joint_state(4))
    bag.close()
    bag.close()  # again: nothing happens
    assert [t for _, t, _ in check_bag(tmp_path / "bag")] == [1, 2, 3, 4]
    assert not list((tmp_path / "bag").glob(".segment_*"))  # no unfinished segment left


def test_a_failed_close_is_raised_at_the_next_rotation(tmp_path, monkeypatch):
    bag = new_bag(tmp_path / "bag")
    bag.write(STATE, 1, joint_state(1))

    def full_disk(segment):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(bag, "_finish", full_disk)
    bag.rotate()
    bag.write(STATE, 2, joint_state(2))
    deadline = time.monotonic() + 10.0
    while not all(f.done() for f in bag._tasks):
        assert time.monotonic() < deadline
        time.sleep(0.01)
    with pytest.raises(RecordingError, match="No space left on device"):
        bag.rotate()


def test_bad_requests_are_refused_with_the_reason(tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(RecordingError, match="exists already"):
        SegmentedBag(tmp_path / "taken")
    with pytest.raises(RecordingError, match="storage 'zip'"):
        SegmentedBag(tmp_path / "other", storage="zip")


def test_the_format_checker_rejects_what_rosbag2_would():
    """The checker is not vacuous: each rule catches its violation."""
    good = yaml.safe_load(GOOD_METADATA)
    check_metadata(good)
    for path, value, message in [
            (("version",), 8, "Jazzy writes 9"),
            (("message_count",), -1, "unsigned"),
            (("topics_with_message_count", 0, "topic_metadata", "offered_qos_profiles"),
             "- history: 1", "not list"),  # a v8 string in a v9 bag
            (("topics_with_message_count", 0, "topic_metadata", "offered_qos_profiles", 0,
              "reliability"), "sometimes", "policy"),
            (("topics_with_message_count", 0, "topic_metadata", "type_description_hash"),
             "RIHS01_xyz", "type hash"),
            (("custom_data",), {"k": 1}, "strings")]:
        bad = yaml.safe_load(GOOD_METADATA)
        node = bad
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
        with pytest.raises(FormatError, match=message):
            check_metadata(bad)
    for key in ("files", "custom_data"):
        bad = yaml.safe_load(GOOD_METADATA)
        del bad[key]
        with pytest.raises(FormatError, match=f"no '{key}'"):
            check_metadata(bad)


GOOD_METADATA = """
version: 9
storage_identifier: mcap
duration: {nanoseconds: 10}
starting_time: {nanoseconds_since_epoch: 5}
message_count: 1
topics_with_message_count:
- topic_metadata:
    name: /sling/joint_states
    type: sensor_msgs/msg/JointState
    serialization_format: cdr
    offered_qos_profiles:
    - {history: keep_all, depth: 10, reliability: reliable, durability: volatile,
       deadline: {sec: 0, nsec: 0}, lifespan: {sec: 0, nsec: 0}, liveliness: system_default,
       liveliness_lease_duration: {sec: 0, nsec: 0}, avoid_ros_namespace_conventions: false}
    type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  message_count: 1
compression_format: ''
compression_mode: ''
relative_file_paths: [bag_0.mcap]
files:
- {path: bag_0.mcap, starting_time: {nanoseconds_since_epoch: 5}, duration: {nanoseconds: 10},
   message_count: 1}
custom_data: {sling.mission: 'scenario: A'}
ros_distro: rosbags
"""
