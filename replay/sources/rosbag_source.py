"""rosbags backend: rosbag2 directories, bare ``.db3`` files and ROS 1 ``.bag`` files.

Several ROS 1 bags (the split files of one recording) are read as one log; a
rosbag2 directory may itself hold several storage files. Messages are merged
in log-time order across files, as rosbags' ``AnyReader`` does, but without
its typestore (decoding is :mod:`replay.decode`'s job, and the project's
definitions fill in where a bag has none).
"""

from __future__ import annotations

import contextlib
import heapq
from collections.abc import Collection, Iterator, Sequence
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.rosbag2.metadata import dump_qos_v8

from replay.sources.base import (
    AttachmentRecord,
    ChannelInfo,
    ClosingSource,
    CorruptLogError,
    MetadataRecord,
    RawMessage,
    normalise_msgtype,
    plain_error,
)

_SCHEMA_ENCODING = {
    (1, MessageDefinitionFormat.MSG): "ros1msg",
    (2, MessageDefinitionFormat.MSG): "ros2msg",
    (2, MessageDefinitionFormat.IDL): "ros2idl",
}


def _channel(cid: int, conns: list[Connection], ros_version: int) -> ChannelInfo:
    first = conns[0]
    fmt = first.msgdef.format
    enc = _SCHEMA_ENCODING.get((ros_version, fmt), "")
    metadata: dict[str, str] = {}
    ext: Any = first.ext
    if ros_version == 2 and getattr(ext, "offered_qos_profiles", None):
        with contextlib.suppress(Exception):  # QoS the YAML dumper cannot take: leave it out
            # the YAML text rosbag2 itself puts in MCAP channel metadata
            metadata["offered_qos_profiles"] = dump_qos_v8(list(ext.offered_qos_profiles))
    if ros_version == 1 and first.digest:
        metadata["md5sum"] = first.digest
    name = first.msgtype if ros_version == 2 else first.msgtype.replace("/msg/", "/")
    return ChannelInfo(
        id=cid,
        topic=first.topic,
        msgtype=normalise_msgtype(first.msgtype),
        message_encoding="ros1" if ros_version == 1 else "cdr",
        schema_name=name,
        schema_encoding=enc,
        schema_text=first.msgdef.data if enc else "",
        metadata=metadata,
        message_count=sum(c.msgcount for c in conns),
    )


class RosbagSource(ClosingSource):
    """rosbag2 (directory or ``.db3``) or ROS 1 (one or more ``.bag``) as a LogSource.

    Args:
        paths: One rosbag2 directory / ``.db3`` file, or one or more ``.bag`` files.

    Raises:
        CorruptLogError: rosbags cannot open the bag.
    """

    def __init__(self, paths: Sequence[Path]) -> None:
        self.paths = tuple(paths)
        self.warnings: list[str] = []
        self.ros_version = 1 if all(p.suffix == ".bag" for p in paths) else 2
        self.profile = "ros1" if self.ros_version == 1 else "ros2"
        self._readers: list[Any] = []
        try:
            for p in paths:
                if self.ros_version == 2:
                    _check_metadata(p)
                reader = Reader1(p) if self.ros_version == 1 else Reader2(p)
                reader.open()
                self._readers.append(reader)
        except CorruptLogError:
            self.close()
            raise
        except Exception as err:  # rosbags raises ReaderError, KeyError, sqlite3 errors ...
            self.close()
            where = ", ".join(map(str, paths))
            text = plain_error(err)
            for p in paths:  # rosbags names the path itself: once is enough
                text = text.replace(f"{p}: ", "").replace(f" at {p}", "")
            raise CorruptLogError(f"{where}: could not open bag: {text}") from None
        self._build_channels()

    def _build_channels(self) -> None:
        by_key: dict[tuple[str, str], list[Connection]] = {}
        for reader in self._readers:
            for conn in reader.connections:
                by_key.setdefault((conn.topic, conn.msgtype), []).append(conn)
        self._channels: dict[int, ChannelInfo] = {}
        self._conn_channel: dict[tuple[str, str], ChannelInfo] = {}
        for cid, (key, conns) in enumerate(sorted(by_key.items()), start=1):
            self._channels[cid] = self._conn_channel[key] = _channel(cid, conns, self.ros_version)
        starts = [r.start_time for r in self._readers if r.message_count]
        ends = [r.end_time for r in self._readers if r.message_count]
        # rosbags' end_time is one past the last message.
        self._range = (min(starts), max(ends) - 1) if starts else (0, 0)

    def channels(self) -> list[ChannelInfo]:
        """All channels (topic + type pairs), in id order."""
        return list(self._channels.values())

    def time_range_ns(self) -> tuple[int, int]:
        """First and last message time (ns)."""
        return self._range

    def message_counts(self) -> dict[int, int]:
        """Messages per channel id (from the bag's index)."""
        return {cid: c.message_count for cid, c in self._channels.items()}

    def definitions(self) -> dict[str, str]:
        """``pkg/msg/Type`` → definition text carried by the bag (none for most rosbag2)."""
        return {c.msgtype: c.schema_text for c in self._channels.values() if c.schema_text}

    def metadata(self) -> list[MetadataRecord]:
        """Bags carry no MCAP metadata records."""
        return []

    def attachments(self) -> list[AttachmentRecord]:
        """Bags carry no attachments."""
        return []

    def raw_messages(
        self,
        start_ns: int | None = None,
        end_ns: int | None = None,
        topics: Collection[str] | None = None,
    ) -> Iterator[RawMessage]:
        """Messages with ``start_ns <= t < end_ns`` (on ``topics``), merged in time order."""
        gens = []
        for r in self._readers:
            conns = [c for c in r.connections if topics is None or c.topic in topics]
            if conns:
                gens.append(r.messages(connections=conns, start=start_ns, stop=end_ns))
        try:
            for conn, t_ns, data in heapq.merge(*gens, key=lambda x: x[1]):
                info = self._conn_channel[(conn.topic, conn.msgtype)]
                yield RawMessage(info, t_ns, t_ns, bytes(data))
        except Exception as err:  # storage errors surface while iterating
            raise CorruptLogError(
                f"{self.paths[0]}: could not read messages: {plain_error(err)}"
            ) from None

    def close(self) -> None:
        """Close every reader."""
        for r in self._readers:
            with contextlib.suppress(Exception):  # a half-open reader; nothing to report
                r.close()
        self._readers = []


def _check_metadata(path: Path) -> None:
    """A rosbag2 directory's ``metadata.yaml`` must be a mapping (rosbags fails obscurely).

    Raises:
        CorruptLogError: it is empty, not YAML, or not a mapping.
    """
    meta = (path if path.is_dir() else path.parent) / "metadata.yaml"
    if not meta.is_file():
        return
    import yaml

    try:
        doc = yaml.safe_load(meta.read_bytes())
    except (yaml.YAMLError, OSError, UnicodeDecodeError) as err:
        raise CorruptLogError(f"{meta}: not readable YAML ({plain_error(err)})") from None
    if not isinstance(doc, dict) or "rosbag2_bagfile_information" not in doc:
        raise CorruptLogError(
            f"{meta}: not a rosbag2 metadata file (empty, or no "
            "rosbag2_bagfile_information mapping)"
        )
