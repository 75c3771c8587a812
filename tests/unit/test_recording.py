"""The bag writer and its recovery (no ROS graph): what it writes reads back with
rosbags and, as rosbag2 Jazzy would read it, with the mcap library; what a
SIGKILL leaves is recovered to the last flush."""
from __future__ import annotations

import random
import select
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import yaml
from mcap.reader import NonSeekingReader, make_reader
from rosbags.highlevel import AnyReader

from sling_ros.recording.bag import TYPESTORE, RecordingError, SplitBag, recover
from tests.rosbag2_format import FormatError, check_bag, check_metadata

JointState = TYPESTORE.types["sensor_msgs/msg/JointState"]
Header = TYPESTORE.types["std_msgs/msg/Header"]
Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
STRING = TYPESTORE.types["std_msgs/msg/String"]
STATE = "/sling/joint_states"
MISSION = {"sling.mission": "scenario: A\n"}


def joint_state(k: int) -> bytes:
    msg = JointState(Header(Time(k, 0), ""), ["hub", "tether_reel"],
                     np.array([0.1 * k, 1.0 + k]), np.array([0.05, 0.5]), np.array([2.0 * k, 0.0]))
    return TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")


def new_bag(path, **kw) -> SplitBag:
    bag = SplitBag(path, MISSION, **kw)
    bag.add_topic(STATE, "sensor_msgs/msg/JointState")
    return bag


def read(path):
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def files(path) -> list[str]:
    return sorted(p.name for p in path.iterdir())


def test_split_by_duration_reads_back_in_order_as_rosbag2_reads_it(tmp_path):
    bag = new_bag(tmp_path / "bag", max_duration=10.0)
    for k in range(30):
        bag.write(STATE, k * 10**9, joint_state(k))
        bag.flush()
    bag.flush()  # nothing new: nothing happens
    bag.close()
    assert files(tmp_path / "bag") == ["bag_0.mcap", "bag_1.mcap", "bag_2.mcap", "metadata.yaml"]
    ours = read(tmp_path / "bag")
    assert [t for _, t, _ in ours] == [k * 10**9 for k in range(30)]
    assert [m.header.stamp.sec for _, _, m in ours] == list(range(30))
    theirs = check_bag(tmp_path / "bag")
    assert [(topic, t) for topic, t, _ in theirs] == [(topic, t) for topic, t, _ in ours]
    for (_, _, a), (_, _, b) in zip(ours, theirs):  # the same values by both decoders
        assert (list(a.name), list(a.position), list(a.velocity), list(a.effort)) == (
            list(b.name), list(b.position), list(b.velocity), list(b.effort))
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    assert [f["message_count"] for f in info["rosbag2_bagfile_information"]["files"]] == [10] * 3
    assert info["rosbag2_bagfile_information"]["custom_data"] == MISSION


def test_split_by_size_keeps_files_near_the_limit(tmp_path):
    limit = 3000
    bag = new_bag(tmp_path / "bag", max_size=limit)
    for k in range(200):
        bag.write(STATE, k, joint_state(k))
        if k % 5 == 4:
            bag.flush()
    bag.close()
    mcaps = sorted((tmp_path / "bag").glob("*.mcap"), key=lambda p: int(p.stem.split("_")[1]))
    assert len(mcaps) > 3
    for path in mcaps[:-1]:  # a file ends at the first write that finds it at the limit:
        with path.open("rb") as stream:  # its last chunk began below the limit, ended past it
            last = max(make_reader(stream).get_summary().chunk_indexes,
                       key=lambda c: c.chunk_start_offset)
        assert last.chunk_start_offset < limit <= (
            last.chunk_start_offset + last.chunk_length + last.message_index_length), path.name
    assert [t for _, t, _ in check_bag(tmp_path / "bag")] == list(range(200))


def test_a_topic_added_later_is_in_the_following_messages(tmp_path):
    bag = new_bag(tmp_path / "bag", max_duration=1e-9)
    bag.write(STATE, 1, joint_state(1))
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


def abandon(bag: SplitBag) -> None:
    """What a SIGKILL does to the writer: its file descriptor closed, nothing more
    written (the messages since the last flush are in the writer's own buffers)."""
    bag._file.stream.close()


def test_recover_completes_the_file_left_open_up_to_its_last_flush(tmp_path):
    bag = new_bag(tmp_path / "bag", max_duration=6.0)
    for k in range(12):
        bag.write(STATE, k * 10**9, joint_state(k))
        if k == 8:
            bag.flush()
    abandon(bag)  # bag_0 finished (0..5), bag_1 open: 6..8 flushed, 9..11 not
    before = read(tmp_path / "bag")  # what metadata.yaml lists reads as it is
    assert [t for _, t, _ in before] == [k * 10**9 for k in range(6)]
    with (tmp_path / "bag" / "bag_1.mcap").open("rb") as stream:  # the mcap library reads
        got = []                                                  # the unfinished file
        with pytest.raises(Exception):
            for _, _, message in NonSeekingReader(stream).iter_messages(log_time_order=False):
                got.append(message.log_time)
    assert got == [k * 10**9 for k in range(6, 9)]
    done = recover(tmp_path / "bag")
    assert done.completed == ["bag_1.mcap"] and done.messages == 3
    assert [t for _, t, _ in read(tmp_path / "bag")] == [k * 10**9 for k in range(9)]
    assert [t for _, t, _ in check_bag(tmp_path / "bag")] == [k * 10**9 for k in range(9)]
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    assert info["rosbag2_bagfile_information"]["custom_data"] == MISSION
    assert not recover(tmp_path / "bag")  # nothing more to do
    assert files(tmp_path / "bag") == ["bag_0.mcap", "bag_1.mcap", "metadata.yaml"]


def test_recover_completes_a_file_killed_while_it_was_being_finished(tmp_path):
    """Killed while writing a file's summary, before metadata.yaml listed it: every
    message is in its data section; the summary's repeated records are not taken
    twice."""
    bag = new_bag(tmp_path / "bag", max_duration=5.0)
    for k in range(8):
        bag.write(STATE, k * 10**9, joint_state(k))
    bag.close()
    listed = [bag.files[0].entry()]  # what metadata.yaml said before the last file ended
    last = tmp_path / "bag" / "bag_1.mcap"
    last.write_bytes(last.read_bytes()[:-60])  # the footer and the end of the summary cut
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info.update(files=listed, relative_file_paths=["bag_0.mcap"])
    (tmp_path / "bag" / "metadata.yaml").write_text(yaml.safe_dump(meta))
    assert recover(tmp_path / "bag").completed == ["bag_1.mcap"]
    assert [t for _, t, _ in check_bag(tmp_path / "bag")] == [k * 10**9 for k in range(8)]


def test_recover_leaves_a_file_a_live_writer_holds(tmp_path):
    bag = new_bag(tmp_path / "bag", max_duration=1.0)
    bag.write(STATE, 0, joint_state(0))
    bag.write(STATE, 2 * 10**9, joint_state(2))  # bag_0 finished, bag_1 being written
    bag.flush()
    listed = (tmp_path / "bag" / "metadata.yaml").read_text()
    done = recover(tmp_path / "bag")
    assert done.still_recording == ["bag_1.mcap"] and not done.completed
    assert (tmp_path / "bag" / "metadata.yaml").read_text() == listed  # the writer's own
    bag.close()
    assert [t for _, t, _ in check_bag(tmp_path / "bag")] == [0, 2 * 10**9]


WRITER = textwrap.dedent("""
    import sys, time
    from tests.unit.test_recording import STATE, joint_state, new_bag
    bag = new_bag(sys.argv[1], max_duration=0.25)
    k, flushed = 0, time.monotonic()
    while True:
        bag.write(STATE, k * 1_000_000, joint_state(k))
        k += 1
        if time.monotonic() - flushed > 0.1:
            bag.flush()
            flushed = time.monotonic()
            print(k, flush=True)  # every message before the k-th is in the kernel's hands
        time.sleep(0.0005)
""")


def test_sigkill_at_random_moments_loses_only_what_came_after_the_last_flush(tmp_path):
    """A writer at ~1 kHz, splitting every 0.25 s of stamps and flushing every
    0.1 s, killed at random moments (a split, a flush, a chunk half written):
    the recovered bag holds every message up to the last flush it announced, in
    order, and nothing else."""
    rng = random.Random(20261218)
    for attempt in range(6):
        path = tmp_path / f"bag{attempt}"
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)],
                                stdout=subprocess.PIPE, text=True)
        try:
            ready, _, _ = select.select([proc.stdout], [], [], 30.0)  # started: its first flush
            assert ready, "the writer never flushed"
            time.sleep(rng.uniform(0.0, 1.0))
            proc.send_signal(signal.SIGKILL)
            out, _ = proc.communicate(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
        announced = int(out.split()[-1])
        recover(path)
        got = [t for _, t, _ in check_bag(path)]
        assert announced > 0 and len(got) >= announced, (attempt, announced, len(got))
        assert got == [k * 1_000_000 for k in range(len(got))]  # a prefix: no gap, no stranger
        assert [t for _, t, _ in read(path)] == got


def test_bad_requests_are_refused_with_the_reason(tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(RecordingError, match="exists already"):
        SplitBag(tmp_path / "taken")
    with pytest.raises(RecordingError, match="no metadata.yaml"):
        recover(tmp_path / "taken")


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


def test_a_bag_short_of_the_supervisors_states_degrades_a_complete_run(tmp_path):
    """`sling run`'s count of the bag's states against the supervisor's: what the
    middleware lost to a stalled recorder is a violation, never a clean run."""
    from sling_ros.launcher.mission import EXIT_CODES, _check_recording
    from sling_ros.recording.bag import message_counts
    bag = new_bag(tmp_path / "bag")
    for k in range(30):
        bag.write(STATE, k * 10**9, joint_state(k))
    bag.close()
    assert message_counts(tmp_path / "bag") == {STATE: 30}
    assert message_counts(tmp_path / "none") == {}
    enough = {"steps": 30, "outcome": "complete", "violations": []}
    assert _check_recording(tmp_path / "bag", enough, 0) == 0 and enough["violations"] == []
    short = {"steps": 31, "outcome": "complete", "violations": []}
    assert _check_recording(tmp_path / "bag", short, 0) == EXIT_CODES["degraded"]
    assert short["outcome"] == "degraded"
    assert short["violations"] == ["recording incomplete: the bag holds 30 states of the 31 the "
                                   "supervisor took"]
    tripped = {"steps": 31, "outcome": "tripped", "violations": ["tension"]}
    assert _check_recording(tmp_path / "bag", tripped, 1) == 1 and tripped["outcome"] == "tripped"
    assert len(tripped["violations"]) == 2
