"""Crash-safe rosbag2 recording with rosbags: a bag split into short files.

rosbags writes a storage file's index and the bag's metadata.yaml only when it
closes, so a recorder killed mid-file would leave nothing readable. Here every
segment (about a second of data) is a complete file written and closed by
rosbags, moved into the bag, and metadata.yaml is rewritten atomically to list
every closed file, as a split rosbag2 bag (`ros2 bag record -d`) lists its
files. A SIGKILL loses only the open segment. No rclpy here.
"""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import Sequence

import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
SUFFIXES = {"mcap": ".mcap", "sqlite3": ".db3"}
ROSBAG2_VERSION = 9  # Jazzy's
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)  # its RIHS01 hashes equal the publishers'


class RecordingError(RuntimeError):
    pass


class SegmentedBag:
    """A rosbag2 bag written as closed segments; `write` raw CDR, `rotate` each second."""

    def __init__(self, path: str | Path, storage: str = "mcap", custom_data: dict | None = None):
        if storage not in STORAGES:
            raise RecordingError(f"storage {storage!r}: must be one of {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise RecordingError(f"bag {str(self.path)!r} exists already; not overwriting it")
        self.path.mkdir(parents=True)
        self.storage = storage
        self.custom_data = dict(custom_data or {})
        self.topics: dict[str, tuple[str, tuple[Qos, ...]]] = {}
        self.counts: dict[str, int] = {}  # messages per topic, closed and open segments
        self._writer: Writer | None = None
        self._connections: dict = {}
        self._pending = 0  # messages in the open segment
        self._files: list[dict] = []  # metadata of the closed segments
        self._topic_meta: dict[str, dict] = {}
        self._index = 0

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        if topic in self.topics:
            return
        self.topics[topic] = (msgtype, tuple(offered_qos))
        self.counts[topic] = 0
        if self._writer is not None:
            self._connect(topic)

    def write(self, topic: str, timestamp_ns: int, raw: bytes) -> None:
        if self._writer is None:
            self._open()
        self._writer.write(self._connections[topic], timestamp_ns, raw)
        self.counts[topic] += 1
        self._pending += 1

    def rotate(self) -> None:
        """Close the open segment (if it holds anything) and make it part of the bag."""
        if self._writer is None or (self._pending == 0 and self._files):
            return
        self._writer.close()
        self._writer = None
        segment_dir = self._segment_dir(self._index)
        name = f"{self.path.name}_{self._index}{SUFFIXES[self.storage]}"
        (segment_dir / f"{segment_dir.name}{SUFFIXES[self.storage]}").replace(self.path / name)
        info = yaml.safe_load((segment_dir / "metadata.yaml").read_text())
        info = info["rosbag2_bagfile_information"]
        shutil.rmtree(segment_dir)
        for entry in info["topics_with_message_count"]:
            meta = entry["topic_metadata"]
            self._topic_meta.setdefault(meta["name"], {"meta": meta, "count": 0})
            self._topic_meta[meta["name"]]["count"] += entry["message_count"]
        self._files.append({"path": name, "starting_time": info["starting_time"],
                            "duration": info["duration"], "message_count": info["message_count"],
                            "template": info})
        self._index += 1
        self._pending = 0
        self._write_metadata()

    def close(self) -> None:
        if self._writer is None and not self._files:
            self._open()  # an empty bag is still a bag
        self.rotate()
        if self._writer is not None:  # nothing new since the last segment
            self._writer.close()
            shutil.rmtree(self._segment_dir(self._index), ignore_errors=True)
            self._writer = None

    # ------------------------------------------------------------------ internals
    def _segment_dir(self, index: int) -> Path:
        return self.path / f".segment_{index}"

    def _open(self) -> None:
        self._writer = Writer(self._segment_dir(self._index), version=ROSBAG2_VERSION,
                              storage_plugin=STORAGES[self.storage])
        for key, value in self.custom_data.items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        self._connections = {}
        for topic in self.topics:
            self._connect(topic)

    def _connect(self, topic: str) -> None:
        msgtype, qos = self.topics[topic]
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=list(qos))

    def _write_metadata(self) -> None:
        nonempty = [f for f in self._files if f["message_count"]] or self._files[:1]
        start = min(f["starting_time"]["nanoseconds_since_epoch"] for f in nonempty)
        end = max(f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
                  for f in nonempty)
        template = self._files[0]["template"]
        info = {
            **template,
            "relative_file_paths": [f["path"] for f in self._files],
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f["message_count"] for f in self._files),
            "topics_with_message_count": [
                {"topic_metadata": t["meta"], "message_count": t["count"]}
                for t in self._topic_meta.values()],
            "files": [{k: f[k] for k in ("path", "starting_time", "duration", "message_count")}
                      for f in self._files],
        }
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        tmp.replace(self.path / "metadata.yaml")
