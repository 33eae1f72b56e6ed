"""Bytes → message objects: one private typestore per ROS version, log definitions first.

The project definitions (:mod:`replay.msgs`) fill in only the types a log
carries no definition for. The ROS 2 stores are
:class:`~replay.msgs.ProjectTypestore` s: a type outside the project's own
(a log's other channels, a bag without definitions) loads rosbags' Humble
store the first time ``knows``, ``decode`` or a log definition needs it, so
replaying a log of the project's types never imports it.

ROS 2 ``.idl`` schemas (legacy ``autoware_auto_*`` logs) may hold C
preprocessor lines (``#include``, ``#ifndef`` …), which rosbags' IDL parser
does not take; they are stripped.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field

from replay import ReplayError
from replay.msgs import (
    Typestore,
    msgdef_text,
    new_typestore,
    register_log_definitions,
    ros1_typestore,
    ros2_typestore,
)
from replay.sources.base import ChannelInfo, RawMessage

_IDL_SEP = "=" * 80 + "\n"
_ROS_SCHEMAS = ("ros2msg", "ros2idl", "ros1msg")
_PREPROC = re.compile(r"^\s*#.*$", re.MULTILINE)


class DecodeError(ReplayError):
    """One message could not be decoded (counted by the pipeline, not fatal)."""


def idl_blocks(text: str) -> list[str]:
    """Split an MCAP ``ros2idl`` schema into IDL texts and strip preprocessor lines.

    Args:
        text: One IDL file, or several joined by ``====…\\nIDL: pkg/msg/Type`` headers.

    Returns:
        The IDL sources, each without ``#`` lines.
    """
    if _IDL_SEP in text:
        parts = [p.split("\n", 1)[1] if p.startswith("IDL:") else p for p in text.split(_IDL_SEP)]
    else:
        parts = [text]
    return [_PREPROC.sub("", p) for p in parts if p.strip()]


def _is_project_text(ch: ChannelInfo) -> bool:
    """True when the log's definition is the project's own text (nothing to register)."""
    if ch.schema_encoding not in ("ros2msg", "ros1msg"):
        return False
    try:
        return msgdef_text(ch.msgtype, ch.ros_version).strip() == ch.schema_text.strip()
    except ReplayError:
        return False


def _damage(ch: ChannelInfo) -> str:
    """What makes a ROS channel's schema unusable before it is parsed ("" when nothing)."""
    if ch.message_encoding not in ("cdr", "ros1"):
        return ""
    if ch.schema_encoding not in _ROS_SCHEMAS:
        return f"schema encoding {ch.schema_encoding!r} is not a ROS one"
    if "\ufffd" in ch.schema_text:  # the sources decode schema bytes with errors="replace"
        return "its text is not valid UTF-8"
    return ""


@dataclass
class MessageDecoder:
    """Deserialises raw messages of a log with per-version typestores.

    Attributes:
        warnings: definitions of the log that could not be used (the project's were).
        unusable: ids of the channels whose log definition does not parse or register.
    """

    stores: dict[int, Typestore] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    private: set[int] = field(default_factory=set)  # versions with a store of their own
    unusable: set[int] = field(default_factory=set)

    @classmethod
    def for_channels(cls, channels: Iterable[ChannelInfo]) -> MessageDecoder:
        """Build the typestores for the channels of one log (their definitions win)."""
        dec = cls()
        for ch in channels:
            if not ch.schema_text or not ch.msgtype or _is_project_text(ch):
                continue
            why = _damage(ch)
            if why:
                dec.warnings.append(f"{ch.topic}: log definition of {ch.msgtype} unusable ({why})")
                dec.unusable.add(ch.id)
                continue
            store = dec.store(ch.ros_version, private=True)
            try:
                if ch.schema_encoding == "ros2idl":
                    for block in idl_blocks(ch.schema_text):
                        register_log_definitions(store, {ch.msgtype: block}, "ros2idl")
                elif ch.schema_encoding in ("ros2msg", "ros1msg"):
                    register_log_definitions(
                        store, {ch.msgtype: ch.schema_text}, ch.schema_encoding
                    )
            except ReplayError as err:
                dec.warnings.append(f"{ch.topic}: log definition of {ch.msgtype} unusable ({err})")
                dec.unusable.add(ch.id)
        return dec

    def store(self, ros_version: int, private: bool = False) -> Typestore:
        """The typestore for ROS 1 or ROS 2.

        The project's cached store serves until a log definition must be
        registered (``private``): then this decoder gets its own copy.
        """
        if private and ros_version not in self.private:
            self.stores[ros_version] = new_typestore(ros_version)
            self.private.add(ros_version)
        elif ros_version not in self.stores:
            self.stores[ros_version] = ros2_typestore() if ros_version == 2 else ros1_typestore()
        return self.stores[ros_version]

    def knows(self, ch: ChannelInfo) -> bool:
        """True when the channel's type can be deserialised."""
        return ch.msgtype in self.store(ch.ros_version).types

    def decode(self, raw: RawMessage) -> object:
        """Deserialise one message.

        Raises:
            DecodeError: unknown type or malformed bytes.
        """
        ch = raw.channel
        store = self.store(ch.ros_version)
        try:
            if ch.ros_version == 1:
                return store.deserialize_ros1(raw.data, ch.msgtype)
            return store.deserialize_cdr(raw.data, ch.msgtype)
        except Exception as err:  # rosbags raises SerdeError, struct.error, KeyError ...
            raise DecodeError(
                f"{ch.topic} at {raw.log_time_ns} ns: {ch.msgtype}: {err!r}"
            ) from None
