"""The one small interface every log backend offers to the pipeline.

A :class:`LogSource` reads bytes; it never decodes messages (that is
:mod:`replay.decode`). Times are integer nanoseconds of log time.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Protocol, Self, runtime_checkable

from replay import ReplayError


class LogOpenError(ReplayError):
    """A log could not be opened: missing, unknown format, corrupt or empty."""


class UnknownFormatError(LogOpenError):
    """The path is not a log in any format the project reads."""


class CorruptLogError(LogOpenError):
    """The file claims a known format but its contents cannot be read."""


@dataclass(frozen=True, slots=True)
class ChannelInfo:
    """One channel (topic + type + encoding) of a log.

    Attributes:
        id: Channel id, unique within the source (MCAP channel id or rosbags connection id).
        topic: Topic name.
        msgtype: Normalised ROS type name, ``pkg/msg/Type``.
        message_encoding: ``cdr`` (ROS 2) or ``ros1``.
        schema_name: Type name as the log spells it (``pkg/msg/Type`` or ``pkg/Type``).
        schema_encoding: ``ros2msg``, ``ros2idl``, ``ros1msg`` or ``""`` when the log has none.
        schema_text: The log's own definition text; ``""`` when the log carries none.
        metadata: Channel metadata (MCAP) or QoS/offered profile strings (rosbag2).
        message_count: Messages on the channel, when known without a scan (else -1).
    """

    id: int
    topic: str
    msgtype: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_text: str
    metadata: dict[str, str] = field(default_factory=dict)
    message_count: int = -1

    @property
    def ros_version(self) -> int:
        """1 for ROS 1 (``ros1`` encoding), 2 otherwise."""
        return 1 if self.message_encoding == "ros1" else 2


class RawMessage(NamedTuple):
    """One message as bytes: its channel, log time (ns), publish time (ns) and payload."""

    channel: ChannelInfo
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0


@dataclass(frozen=True, slots=True)
class MetadataRecord:
    """An MCAP metadata record (name + string map), copied verbatim to the output."""

    name: str
    data: dict[str, str]


@dataclass(frozen=True, slots=True)
class AttachmentRecord:
    """An MCAP attachment, copied verbatim to the output."""

    log_time_ns: int
    create_time_ns: int
    name: str
    media_type: str
    data: bytes


class ClosingSource:
    """``with open_log(path) as source:`` closes the source however the block ends."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@runtime_checkable
class LogSource(Protocol):
    """A recorded log, read as raw bytes in log-time order.

    Attributes:
        paths: The files or directories the log was opened from.
        profile: ``ros1`` or ``ros2`` (the encoding of most channels).
        warnings: Problems met while reading (e.g. a truncated file), for the user.
    """

    paths: tuple[Path, ...]
    profile: str
    warnings: list[str]

    def channels(self) -> list[ChannelInfo]:
        """All channels of the log, in id order."""
        ...

    def time_range_ns(self) -> tuple[int, int]:
        """First and last message log time (ns); ``(0, 0)`` for an empty log."""
        ...

    def message_counts(self) -> dict[int, int]:
        """Messages per channel id."""
        ...

    def definitions(self) -> dict[str, str]:
        """The log's own message definitions: ``pkg/msg/Type`` → definition text."""
        ...

    def raw_messages(
        self,
        start_ns: int | None = None,
        end_ns: int | None = None,
        topics: Collection[str] | None = None,
    ) -> Iterator[RawMessage]:
        """Messages with ``start_ns <= log_time < end_ns`` (on ``topics``), in log-time order."""
        ...

    def metadata(self) -> list[MetadataRecord]:
        """Metadata records (MCAP only; other formats give none)."""
        ...

    def attachments(self) -> list[AttachmentRecord]:
        """Attachments (MCAP only; other formats give none)."""
        ...

    def close(self) -> None:
        """Release file handles."""
        ...

    def __enter__(self) -> Self:
        """A source is a context manager (:class:`ClosingSource`): closed at the end."""
        ...

    def __exit__(self, *exc: object) -> None: ...


def normalise_msgtype(name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` → ``pkg/msg/Type``."""
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


def plain_error(err: BaseException) -> str:
    """What a reader's exception says about the file, in the user's words.

    The libraries' own texts ("unpack requires a buffer of 8 bytes", "cannot fit 'int'
    into an offset-sized integer", "'utf-8' codec can't decode byte ...") describe the
    code, not the file; each kind becomes what it means for the bytes read.
    """
    name = type(err).__name__
    text = str(err)
    if name in ("EndOfFile", "EOFError") or "unpack requires" in text:
        return "the file ends inside a record (truncated or damaged)"
    if isinstance(err, UnicodeDecodeError):
        return f"a text field is not UTF-8 (byte {err.start} of the field)"
    if isinstance(err, OverflowError | MemoryError) or "offset-sized" in text:
        return "a record's length or size field is out of range (damaged)"
    if name == "InvalidMagic":
        return "a record has no valid MCAP magic (not MCAP, or damaged)"
    if "CRC" in text or "crc" in text:
        return f"a CRC check failed ({text})"
    if isinstance(err, OSError):
        return err.strerror or text
    return text or name
