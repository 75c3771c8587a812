"""Crash-safe rosbag2 recording with rosbags: a bag split into short files.

rosbags writes a storage file's index and the bag's metadata.yaml only when it
closes, so a recorder killed mid-file would leave nothing readable. Here every
segment (about a second of data) is a complete file written and closed by
rosbags, moved into the bag, and metadata.yaml is rewritten atomically to list
every closed file, as a split rosbag2 bag (`ros2 bag record -d`) lists its
files. A SIGKILL loses only the open segment (and, within ~0.1 s of a
rotation, the one still closing).

Opening and closing a rosbags file costs about 80 ms of (pure-Python) YAML. That
work runs on a worker thread while the next segment, opened there a second
earlier, takes the messages, so receive times stay true during a rotation.
(sqlite3 connections are bound to their thread, so sqlite3 bags rotate in line.)
No rclpy here.
"""
from __future__ import annotations

import shutil
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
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
MISSION_KEY = "sling.mission"  # custom_data entry holding the resolved mission (YAML)
YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when the wheel has it
YAML_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class RecordingError(RuntimeError):
    pass


class _InLine:
    """The worker's interface, running each task at once on the caller's thread."""

    def submit(self, task, *args) -> Future:
        future: Future = Future()
        try:
            future.set_result(task(*args))
        except Exception as error:  # noqa: BLE001 - raised where the result is read
            future.set_exception(error)
        return future

    def shutdown(self, wait: bool = True) -> None:
        pass


@dataclass
class _Segment:
    """One storage file being written: its rosbags writer and its connections."""
    index: int
    directory: Path
    writer: Writer
    connections: dict = field(default_factory=dict)
    messages: int = 0
    handed_over: bool = False  # to the worker, to be closed into the bag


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
        # written by `_finish` only, one segment at a time:
        self._files: list[dict] = []  # metadata of the closed segments
        self._topic_meta: dict[str, dict] = {}
        self._worker = (_InLine() if storage == "sqlite3" else
                        ThreadPoolExecutor(max_workers=1, thread_name_prefix="bag-segments"))
        self._tasks: list[Future] = []  # worker tasks not yet checked for errors
        self._any_handed_over = False
        self._closed = False
        self._unclosed: list[_Segment] = []  # opened and written to, not yet handed over
        self._next_index = 0
        self._current = self._open(self._take_index())
        self._spare: Future | None = self._worker.submit(self._open, self._take_index())

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        if topic in self.topics:
            return
        self.topics[topic] = (msgtype, tuple(offered_qos))
        self.counts[topic] = 0
        self._connect(self._current)

    def write(self, topic: str, timestamp_ns: int, raw: bytes) -> None:
        segment = self._current
        if topic not in segment.connections:  # added while this segment was the spare
            self._connect(segment)
        if not segment.messages:
            self._unclosed.append(segment)
        segment.writer.write(segment.connections[topic], timestamp_ns, raw)
        segment.messages += 1
        self.counts[topic] += 1

    def rotate(self) -> None:
        """Hand the open segment (if it holds anything) to the worker to close; the
        spare segment takes the next messages at once.

        A signal may interrupt this anywhere (the recorder rotates from a timer):
        each step leaves a state that the next rotation or `close` completes. The
        spare is taken before the swap, and a segment written to is closed by
        whichever comes first."""
        self._raise_worker_errors()
        if self._current.messages == 0:
            return
        if self._spare is None:  # an earlier rotation was interrupted before its new spare
            self._spare = self._worker.submit(self._open, self._take_index())
        spare, self._spare = self._spare.result(), None
        self._current = spare
        self._hand_over_written()
        self._spare = self._worker.submit(self._open, self._take_index())

    def close(self) -> None:
        """Close the open segment and wait for the worker; the bag is complete after.
        Safe to call again, and after a rotation that was interrupted."""
        if self._closed:
            return
        self._closed = True
        try:
            self._hand_over_written(including=self._current)
            if not self._any_handed_over:  # an empty bag is a bag
                self._hand_over(self._current)
            if self._spare is not None:
                self._tasks.append(self._worker.submit(self._discard_unused, self._spare))
            self._tasks.append(self._worker.submit(self._discard_unused, self._current))
        finally:
            self._worker.shutdown(wait=True)
        for orphan in self.path.glob(".segment_*"):  # a spare an interrupted rotation dropped
            shutil.rmtree(orphan, ignore_errors=True)
        self._raise_worker_errors()

    # ------------------------------------------------------------------ internals
    def _take_index(self) -> int:
        index, self._next_index = self._next_index, self._next_index + 1
        return index

    def _hand_over_written(self, including: _Segment | None = None) -> None:
        """Hand over, oldest first, every segment written to but the current one
        (`including` it too)."""
        for segment in [s for s in self._unclosed if s is not self._current or s is including]:
            self._hand_over(segment)
            self._unclosed.remove(segment)

    def _hand_over(self, segment: _Segment) -> None:
        if not segment.handed_over:
            segment.handed_over = self._any_handed_over = True
            self._tasks.append(self._worker.submit(self._finish, segment))

    def _raise_worker_errors(self) -> None:
        """Raise in the caller what finished worker tasks raised (a full disk, say)."""
        done = [f for f in self._tasks if f.done()]
        self._tasks = [f for f in self._tasks if not f.done()]
        errors = [f.exception() for f in done if f.exception() is not None]
        if errors:
            raise RecordingError(f"bag {self.path}: {'; '.join(map(str, errors))}") from errors[0]

    def _open(self, index: int) -> _Segment:
        directory = self.path / f".segment_{index}"
        writer = Writer(directory, version=ROSBAG2_VERSION, storage_plugin=STORAGES[self.storage])
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        writer.open()
        segment = _Segment(index, directory, writer)
        self._connect(segment)
        return segment

    def _connect(self, segment: _Segment) -> None:
        for topic, (msgtype, qos) in list(self.topics.items()):
            if topic not in segment.connections:
                segment.connections[topic] = segment.writer.add_connection(
                    topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=list(qos))

    def _discard_unused(self, segment: _Segment | Future) -> None:
        """Remove a segment that holds nothing to keep (the spare, or an empty last one)."""
        if isinstance(segment, Future):
            segment = segment.result()
        if not segment.handed_over and segment.directory.exists():
            segment.writer.close()
            shutil.rmtree(segment.directory, ignore_errors=True)

    def _finish(self, segment: _Segment) -> None:
        """Close a segment, move its file into the bag, and list it in metadata.yaml."""
        segment.writer.close()
        name = f"{self.path.name}_{segment.index}{SUFFIXES[self.storage]}"
        (segment.directory / f"{segment.directory.name}{SUFFIXES[self.storage]}").replace(
            self.path / name)
        info = yaml.load((segment.directory / "metadata.yaml").read_text(), Loader=YAML_LOADER)
        info = info["rosbag2_bagfile_information"]
        shutil.rmtree(segment.directory)
        for entry in info["topics_with_message_count"]:
            meta = entry["topic_metadata"]
            self._topic_meta.setdefault(meta["name"], {"meta": meta, "count": 0})
            self._topic_meta[meta["name"]]["count"] += entry["message_count"]
        self._files.append({"path": name, "starting_time": info["starting_time"],
                            "duration": info["duration"], "message_count": info["message_count"],
                            "template": info})
        self._write_metadata()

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
        tmp.write_text(yaml.dump({"rosbag2_bagfile_information": info}, Dumper=YAML_DUMPER,
                                 sort_keys=False))
        tmp.replace(self.path / "metadata.yaml")
