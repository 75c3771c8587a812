"""rosbag2 bags (Jazzy, format version 9) in MCAP, made for runs that last days.

A bag is split as `ros2 bag record --max-bag-duration/--max-bag-size` splits it:
one MCAP file per split, `<bag>_<index>.mcap`, and a `metadata.yaml` that lists the
finished files. It is written from the start (with the bag's custom data), and
again, atomically, at every split.

Crash safety: `flush` (the recorder calls it every `flush_period`) ends the
open MCAP chunk and hands it to the kernel, so a SIGKILLed recorder loses only
what arrived since. The file it was writing then has no summary and no footer:
`recover` completes it from its records (as `ros2 bag reindex` and
`mcap recover` do) and rewrites metadata.yaml, after which rosbags and the mcap
library read the bag as any other. The writer holds an flock on the file it
writes, so `recover` never touches a file that a live recorder is still writing.
No rclpy here.
"""
from __future__ import annotations

import fcntl
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Sequence

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, DataEnd, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_typestore

ROSBAG2_VERSION = 9  # Jazzy's
ROS_DISTRO = "jazzy"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)  # its RIHS01 hashes equal the publishers'
MISSION_KEY = "sling.mission"  # custom_data entry holding the resolved mission (YAML)
CHUNK_SIZE = 1 << 20  # bytes: a chunk is also ended when it reaches this
MAGIC = b"\x89MCAP0\r\n"
YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when the wheel has it
YAML_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class RecordingError(RuntimeError):
    pass


@dataclass
class Topic:
    """A topic as metadata.yaml and an MCAP channel describe it."""
    name: str
    msgtype: str
    qos: list  # offered profiles, as version-9 metadata lists them
    type_hash: str

    def channel_metadata(self) -> dict[str, str]:  # what rosbag2_storage_mcap writes
        return {"offered_qos_profiles": yaml.dump(self.qos, Dumper=YAML_DUMPER),
                "topic_type_hash": self.type_hash}

    @classmethod
    def of_channel(cls, channel: Channel, msgtype: str) -> Topic:
        """The topic an MCAP channel (of `msgtype`, its schema's name) describes."""
        meta = channel.metadata
        return cls(channel.topic, msgtype, yaml.safe_load(meta.get("offered_qos_profiles", ""))
                   or [], meta.get("topic_type_hash", ""))


@dataclass
class FileInfo:
    """One finished file of the bag: what metadata.yaml says of it."""
    path: str
    start_ns: int = 0
    end_ns: int = 0
    counts: dict[str, int] = field(default_factory=dict)  # messages per topic

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def note(self, topic: str, t_ns: int) -> None:
        self.start_ns = min(self.start_ns, t_ns) if self.message_count else t_ns
        self.end_ns = max(self.end_ns, t_ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def entry(self) -> dict:
        return {"path": self.path, "starting_time": {"nanoseconds_since_epoch": self.start_ns},
                "duration": {"nanoseconds": self.end_ns - self.start_ns},
                "message_count": self.message_count}


def bag_metadata(files: Sequence[FileInfo], topics: dict[str, Topic], custom_data: dict) -> dict:
    """The rosbag2_bagfile_information of a bag (or of one of its files)."""
    full = [f for f in files if f.message_count]
    start = min((f.start_ns for f in full), default=0)
    counts = {name: sum(f.counts.get(name, 0) for f in files) for name in topics}
    return {
        "version": ROSBAG2_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": max((f.end_ns for f in full), default=0) - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(counts.values()),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype, "serialization_format": "cdr",
                                "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash},
             "message_count": counts[name]} for name, t in topics.items()],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [f.entry() for f in files],
        "custom_data": dict(custom_data) or None,
        "ros_distro": ROS_DISTRO,
    }


def message_counts(bag: Path) -> dict[str, int]:
    """Messages per topic, as the bag's metadata.yaml lists them ({} without one)."""
    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return {t["topic_metadata"]["name"]: int(t["message_count"])
                for t in info["topics_with_message_count"]}
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return {}


def write_metadata(bag: Path, info: dict) -> None:
    tmp = bag / "metadata.yaml.tmp"
    tmp.write_text(yaml.dump({"rosbag2_bagfile_information": info}, Dumper=YAML_DUMPER,
                             sort_keys=False))
    tmp.replace(bag / "metadata.yaml")


class _McapFile:
    """One MCAP file being written, locked against `recover` while it is."""

    def __init__(self, path: Path, topics: dict[str, Topic]):
        self.path = path
        self.stream: BinaryIO = path.open("xb")
        fcntl.flock(self.stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        self.writer = Writer(self.stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self.writer.start(profile="ros2", library="sling_ros")
        self.info = FileInfo(path.name)
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        for topic in topics.values():
            self.add(topic)

    def add(self, topic: Topic, definition: tuple[str, str] | None = None) -> None:
        """Register the topic's channel (and its type's schema): `definition` is
        (encoding, text), else the type store's ros2msg text."""
        if topic.msgtype not in self.schemas:
            encoding, text = definition or (
                "ros2msg", TYPESTORE.generate_msgdef(topic.msgtype, ros_version=2)[0])
            self.schemas[topic.msgtype] = self.writer.register_schema(
                topic.msgtype, encoding, text.encode())
        self.channels[topic.name] = self.writer.register_channel(
            topic.name, "cdr", self.schemas[topic.msgtype], topic.channel_metadata())

    def write(self, topic: str, t_ns: int, raw: bytes) -> None:
        self.writer.add_message(self.channels[topic], log_time=t_ns, publish_time=t_ns,
                                data=bytes(raw), sequence=self.info.counts.get(topic, 0))
        self.info.note(topic, t_ns)

    def finish(self, topics: dict[str, Topic], custom_data: dict) -> FileInfo:
        """The summary, the footer and the file's own rosbag2 metadata record."""
        own = {name: topics[name] for name in self.channels}
        serialized = yaml.dump(bag_metadata([self.info], own, custom_data), Dumper=YAML_DUMPER,
                               sort_keys=False)
        self.writer.add_metadata("rosbag2", {"serialized_metadata": serialized,
                                             "ROS_DISTRO": ROS_DISTRO})
        self.writer.finish()
        self.stream.flush()
        os.fsync(self.stream.fileno())
        self.stream.close()  # and with it the lock
        return self.info


class SplitBag:
    """A rosbag2 bag being recorded: `write` raw CDR, `flush` every flush period,
    `close` at the end. Splits when a message's stamp is `max_duration` (s) past
    the file's first, or the file has reached `max_size` (bytes); 0 disables
    either."""

    def __init__(self, path: str | Path, custom_data: dict | None = None,
                 max_duration: float = 0.0, max_size: int = 0):
        self.path = Path(path)
        if self.path.exists():
            raise RecordingError(f"bag {str(self.path)!r} exists already; not overwriting it")
        self.path.mkdir(parents=True)
        self.custom_data = dict(custom_data or {})
        self.max_duration_ns = round(max_duration * 1e9)
        self.max_size = int(max_size)
        self.topics: dict[str, Topic] = {}
        self.counts: dict[str, int] = {}  # messages per topic, in all files
        self.files: list[FileInfo] = []  # the finished ones
        self._file: _McapFile | None = None
        self._closed = False
        self._write_metadata()
        self._open()

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        if topic in self.topics:
            return
        self.topics[topic] = Topic(topic, msgtype, dump_qos_v9(list(offered_qos)),
                                   TYPESTORE.hash_rihs01(msgtype))
        self.counts[topic] = 0
        self._file.add(self.topics[topic])

    def write(self, topic: str, timestamp_ns: int, raw: bytes) -> None:
        info = self._file.info
        if info.message_count and (
                (self.max_duration_ns and timestamp_ns - info.start_ns >= self.max_duration_ns)
                or (self.max_size and self._file.stream.tell() >= self.max_size)):
            self.split()
        self._file.write(topic, timestamp_ns, raw)
        self.counts[topic] += 1

    def flush(self) -> None:
        """End the open chunk and hand it to the kernel: a SIGKILL after this
        loses nothing written before it."""
        self._file.writer.flush()

    def split(self) -> None:
        """Finish the open file, list it in metadata.yaml, open the next."""
        self.files.append(self._file.finish(self.topics, self.custom_data))
        self._file = None
        self._write_metadata()
        self._open()

    def close(self) -> None:
        """Finish the open file (an empty one only if it would be the bag's only
        file: an empty recording is still a bag). Safe to call again."""
        if self._closed:
            return
        self._closed = True
        if self._file is None:  # a split that failed: metadata.yaml lists what is finished
            return
        if self._file.info.message_count or not self.files:
            self.files.append(self._file.finish(self.topics, self.custom_data))
        else:
            self._file.stream.close()
            self._file.path.unlink()
        self._write_metadata()

    def _open(self) -> None:
        self._file = _McapFile(self.path / f"{self.path.name}_{len(self.files)}.mcap", self.topics)

    def _write_metadata(self) -> None:
        write_metadata(self.path, bag_metadata(self.files, self.topics, self.custom_data))


# ---------------------------------------------------------------------- recovery
@dataclass
class Recovery:
    """What `recover` did to a bag."""
    completed: list[str] = field(default_factory=list)  # files it finished
    messages: int = 0  # messages it found in them
    still_recording: list[str] = field(default_factory=list)  # locked by a live recorder

    def __bool__(self) -> bool:
        return bool(self.completed)


def _finished(path: Path) -> bool:
    with path.open("rb") as stream:
        stream.seek(0, os.SEEK_END)
        if stream.tell() < 2 * len(MAGIC):
            return False
        stream.seek(-len(MAGIC), os.SEEK_END)
        return stream.read() == MAGIC


def _locked(path: Path) -> bool:
    with path.open("rb") as stream:
        try:
            fcntl.flock(stream.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(stream.fileno(), fcntl.LOCK_UN)
        return False


def _file_index(bag: Path, path: Path) -> int | None:
    match = re.fullmatch(re.escape(bag.name) + r"_(\d+)\.mcap", path.name)
    return int(match.group(1)) if match else None


def _complete(path: Path, custom_data: dict) -> int:
    """Rewrite an unfinished MCAP file from the records it holds up to where it
    ends (a chunk cut short is dropped), then finish it. Returns its messages."""
    schemas: dict[int, Schema] = {}
    topics: dict[int, Topic] = {}
    tmp = path.with_name(path.name + ".recovering")
    out = None
    kept = 0
    with path.open("rb") as source:
        try:
            for record in StreamReader(source).records:
                if isinstance(record, DataEnd):
                    break  # killed while it finished the file: the summary repeats the rest
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel) and record.id not in topics:
                    schema = schemas[record.schema_id]
                    topics[record.id] = Topic.of_channel(record, schema.name)
                    if out is None:
                        out = _McapFile(tmp, {})
                    out.add(topics[record.id], (schema.encoding, schema.data.decode()))
                elif isinstance(record, Message) and record.channel_id in topics:
                    out.write(topics[record.channel_id].name, record.log_time, record.data)
                    kept += 1
        except Exception:  # noqa: BLE001 - the file ends inside a record: keep what came before
            pass
    if out is None:  # not even a channel: an empty file
        out = _McapFile(tmp, {})
    out.finish({t.name: t for t in topics.values()}, custom_data)
    tmp.replace(path)
    return kept


def _read_file(path: Path) -> tuple[FileInfo, dict[str, Topic]]:
    """A finished file's metadata.yaml entry and topics, from its own summary."""
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None or summary.statistics is None:
        raise RecordingError(f"{path}: an MCAP file without a summary")
    stats = summary.statistics
    info, topics = FileInfo(path.name, stats.message_start_time, stats.message_end_time), {}
    for channel in summary.channels.values():
        topics[channel.topic] = Topic.of_channel(channel,
                                                 summary.schemas[channel.schema_id].name)
        info.counts[channel.topic] = (info.counts.get(channel.topic, 0)
                                      + stats.channel_message_counts.get(channel.id, 0))
    return info, topics


def recover(bag: str | Path) -> Recovery:
    """Complete the files a killed recorder left unfinished and list every file
    in metadata.yaml. A bag with nothing to recover is left untouched.

    Raises
    ------
    RecordingError
        Not a bag directory, or a file that cannot be read even from its start.
    """
    bag = Path(bag)
    meta_path = bag / "metadata.yaml"
    if not meta_path.is_file():
        raise RecordingError(f"{bag}: no metadata.yaml; not a rosbag2 bag")
    info = yaml.load(meta_path.read_text(), Loader=YAML_LOADER)["rosbag2_bagfile_information"]
    present = sorted((p for p in bag.glob("*.mcap") if _file_index(bag, p) is not None),
                     key=lambda p: _file_index(bag, p))
    done = Recovery(still_recording=[p.name for p in present if _locked(p)])
    if done.still_recording or [p.name for p in present] == info.get("relative_file_paths"):
        return done  # a live recorder owns metadata.yaml; or all is listed
    custom = info.get("custom_data") or {}
    for path in present:
        if not _finished(path):
            done.messages += _complete(path, custom)
            done.completed.append(path.name)
    files, topics = [], {}
    for path in present:
        file, own = _read_file(path)
        files.append(file)
        for name, topic in own.items():
            topics.setdefault(name, topic)
    write_metadata(bag, bag_metadata(files, topics, custom))
    return done
