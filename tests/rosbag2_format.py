"""What `ros2 bag info` / `ros2 bag play` on Jazzy require of a bag, checked without them.

There is no rosbag2 on this machine, so the rules of its reader are written out
here from its source, and the MCAP files are opened with the `mcap` library (the
Python side of the library rosbag2_storage_mcap is built on), not with rosbags:
- metadata.yaml: `YAML::convert<BagMetadata>::decode` and its sub-structs in
  rosbag2_storage/include/rosbag2_storage/yaml.hpp: which keys each format version
  requires, with which types; v9 stores offered QoS profiles as a list, not a string;
- QoS policies: rosbag2_storage/src/rosbag2_storage/qos.cpp reads names from v9
  on with rmw's `*_from_str`. An unknown name becomes UNKNOWN there, which a player
  cannot offer; this check refuses it (stricter than rosbag2), and requires `depth`
  for every history, as rosbags writes it;
- MCAP files: `MCAPStorage::read_metadata` in rosbag2_storage_mcap/src/mcap_storage.cpp
  needs a Statistics record and a schema per channel; it reads the channel's
  `offered_qos_profiles` and a `rosbag2` metadata record's `serialized_metadata`,
  both required here because the recorder must record them.
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

HISTORY = {"system_default", "keep_last", "keep_all", "unknown"}
RELIABILITY = {"system_default", "reliable", "best_effort", "best_available", "unknown"}
DURABILITY = {"system_default", "transient_local", "volatile", "best_available", "unknown"}
LIVELINESS = {"system_default", "automatic", "manual_by_topic", "best_available", "unknown"}
RIHS01 = re.compile(r"RIHS01_[0-9a-f]{64}")


class FormatError(AssertionError):
    pass


def need(node: dict, key: str, kind, where: str):
    if not isinstance(node, dict) or key not in node:
        raise FormatError(f"{where}: no {key!r}")
    value = node[key]
    if kind is int and (isinstance(value, bool) or not isinstance(value, int) or value < 0):
        raise FormatError(f"{where}.{key} = {value!r}: not an unsigned integer")
    if kind is not int and not isinstance(value, kind):
        raise FormatError(f"{where}.{key} = {value!r}: not {kind.__name__}")
    return value


def check_time(node, key, inner, where):
    need(need(node, key, dict, where), inner, int, f"{where}.{key}")


def check_qos(profile: dict, where: str) -> None:
    for key, names in (("history", HISTORY), ("reliability", RELIABILITY),
                       ("durability", DURABILITY), ("liveliness", LIVELINESS)):
        if need(profile, key, str, where) not in names:
            raise FormatError(f"{where}.{key} = {profile[key]!r}: not a policy rmw knows")
    need(profile, "depth", int, where)
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        for part in ("sec", "nsec"):
            need(need(profile, key, dict, where), part, int, f"{where}.{key}")
    need(profile, "avoid_ros_namespace_conventions", bool, where)


def check_metadata(info: dict, where: str = "rosbag2_bagfile_information") -> None:
    """The rules of rosbag2 Jazzy's metadata decoder, for version 9."""
    if need(info, "version", int, where) != 9:
        raise FormatError(f"{where}.version = {info['version']}: Jazzy writes 9")
    need(info, "storage_identifier", str, where)
    check_time(info, "duration", "nanoseconds", where)
    check_time(info, "starting_time", "nanoseconds_since_epoch", where)
    need(info, "message_count", int, where)
    for i, entry in enumerate(need(info, "topics_with_message_count", list, where)):
        here = f"{where}.topics_with_message_count[{i}]"
        meta = need(entry, "topic_metadata", dict, here)
        for key in ("name", "type", "serialization_format", "type_description_hash"):
            need(meta, key, str, f"{here}.topic_metadata")
        if not RIHS01.fullmatch(meta["type_description_hash"]):
            raise FormatError(f"{here}: type hash {meta['type_description_hash']!r}")
        for j, profile in enumerate(need(meta, "offered_qos_profiles", list, here)):
            check_qos(profile, f"{here}.offered_qos_profiles[{j}]")
        need(entry, "message_count", int, here)
    for key in ("compression_format", "compression_mode", "ros_distro"):
        need(info, key, str, where)
    if not all(isinstance(p, str) for p in need(info, "relative_file_paths", list, where)):
        raise FormatError(f"{where}.relative_file_paths: not a list of strings")
    for i, entry in enumerate(need(info, "files", list, where)):
        here = f"{where}.files[{i}]"
        need(entry, "path", str, here)
        check_time(entry, "starting_time", "nanoseconds_since_epoch", here)
        check_time(entry, "duration", "nanoseconds", here)
        need(entry, "message_count", int, here)
    if "custom_data" not in info:  # read unconditionally from v6 on; null is an empty map
        raise FormatError(f"{where}: no 'custom_data'")
    custom = info["custom_data"]
    if custom is not None and not (isinstance(custom, dict) and all(
            isinstance(k, str) and isinstance(v, str) for k, v in custom.items())):
        raise FormatError(f"{where}.custom_data: not a map of strings to strings")


def read_mcap(path: Path) -> dict:
    """One MCAP file as rosbag2_storage_mcap reads it, every message decoded from the
    definitions stored in the file. Returns its statistics, topics and messages."""
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        if reader.get_header().profile != "ros2":
            raise FormatError(f"{path.name}: MCAP profile {reader.get_header().profile!r}")
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise FormatError(f"{path.name}: no Statistics record")
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        if not records or "serialized_metadata" not in records[0].metadata:
            raise FormatError(f"{path.name}: no rosbag2 metadata record")
        check_metadata(yaml.safe_load(records[0].metadata["serialized_metadata"]),
                       f"{path.name}: serialized_metadata")
        topics = {}
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            if schema is None or schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                raise FormatError(f"{path.name}: channel {channel.topic}: schema or encoding")
            if "offered_qos_profiles" not in channel.metadata:
                raise FormatError(f"{path.name}: channel {channel.topic}: no offered QoS")
            profiles = yaml.safe_load(channel.metadata["offered_qos_profiles"]) or []
            for j, profile in enumerate(profiles):
                check_qos(profile, f"{path.name}: {channel.topic} offered_qos_profiles[{j}]")
            topics[channel.topic] = {"type": schema.name,
                                     "count": summary.statistics.channel_message_counts.get(
                                         channel.id, 0)}
        messages = [(channel.topic, message.log_time, decoded)
                    for _, channel, message, decoded in reader.iter_decoded_messages()]
        return {"statistics": summary.statistics, "topics": topics, "messages": messages}


def check_bag(bag: Path) -> list[tuple[str, int, object]]:
    """Check a split MCAP bag as rosbag2 reads it; return every message, decoded by
    mcap_ros2, as (topic, log time ns, message) in file order."""
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    check_metadata(info)
    files = info["files"]
    if info["relative_file_paths"] != [f["path"] for f in files]:
        raise FormatError("relative_file_paths and files disagree")
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    messages = []
    for entry in files:
        read = read_mcap(bag / entry["path"])
        stats = read["statistics"]
        got = (stats.message_count, stats.message_start_time,
               stats.message_end_time - stats.message_start_time)
        listed = (entry["message_count"], entry["starting_time"]["nanoseconds_since_epoch"],
                  entry["duration"]["nanoseconds"])
        if got != listed and (stats.message_count or entry["message_count"]):
            raise FormatError(f"{entry['path']}: metadata.yaml lists {listed}, the file has {got}")
        for topic, t in read["topics"].items():
            counts[topic] = counts.get(topic, 0) + t["count"]
            types[topic] = t["type"]
        messages += read["messages"]
    listed_counts = {t["topic_metadata"]["name"]: t["message_count"]
                     for t in info["topics_with_message_count"]}
    listed_types = {t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
                    for t in info["topics_with_message_count"]}
    if listed_counts != counts or listed_types != types:
        raise FormatError(f"per-topic counts or types: metadata.yaml {listed_counts} "
                          f"{listed_types}, files {counts} {types}")
    if info["message_count"] != sum(counts.values()) or len(messages) != sum(counts.values()):
        raise FormatError("message_count disagrees with the files")
    stamps = [f["starting_time"]["nanoseconds_since_epoch"] for f in files if f["message_count"]]
    if stamps and info["starting_time"]["nanoseconds_since_epoch"] != min(stamps):
        raise FormatError("starting_time is not the first file's")
    return messages
