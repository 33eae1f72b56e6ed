"""Predictions, tracks, metrics and markers → ROS messages and bytes (CDR or ROS 1).

:class:`Encoder` holds one output typestore; :mod:`replay.encode.messages`
builds the message objects.
"""

from __future__ import annotations

from typing import Any

from replay.encode.builder import Builder, output_typestore, schema_text


class Encoder:
    """Serialises the ``/silm/`` messages for one output profile.

    Args:
        ros_version: 2 (CDR, ``ros2msg`` schemas) or 1 (ROS 1, ``ros1msg`` schemas).
    """

    def __init__(self, ros_version: int = 2) -> None:
        self.ros_version = ros_version
        self.store = output_typestore(ros_version)
        self.builder = Builder(self.store)
        self.message_encoding = "ros1" if ros_version == 1 else "cdr"
        self.schema_encoding = "ros1msg" if ros_version == 1 else "ros2msg"

    def schema(self, typename: str) -> tuple[str, str, bytes]:
        """MCAP schema (name, encoding, data) for ``typename`` (``pkg/msg/Type``)."""
        name = typename.replace("/msg/", "/") if self.ros_version == 1 else typename
        text = schema_text(self.store, typename, self.ros_version)
        return name, self.schema_encoding, text.encode()

    def serialize(self, msg: Any, typename: str) -> bytes:
        """Message object → bytes in the output encoding."""
        if self.ros_version == 1:
            return bytes(self.store.serialize_ros1(msg, typename))
        return bytes(self.store.serialize_cdr(msg, typename))
