"""Build rosbags message objects with defaults for the fields a caller leaves out.

The same calls then work against ROS 1 and ROS 2 layouts (``Header.seq``,
Humble's extra ``Marker`` fields …), and serialise to CDR or ROS 1 bytes.
"""

from __future__ import annotations

import functools
import re
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import get_types_from_msg

from replay.msgs import Typestore, msgdef_text, new_typestore, project_definitions, ros2_typestore

_NUMPY = {
    "bool": np.bool_,
    "int8": np.int8,
    "uint8": np.uint8,
    "byte": np.uint8,
    "char": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}

_UUID_ROS1 = "uint8[16] uuid\n"
_BOUND = re.compile(r"\[<=\d+\]")


@functools.cache
def output_typestore(ros_version: int) -> Typestore:
    """The typestore the writer encodes with (one a process: the writer never changes it;
    the ROS 1 one takes 0.1 s to build, once per run of ``replay score``'s workers before).

    For ROS 1 the autoware and ``unique_identifier_msgs`` types (ROS 2 packages)
    are added from the project's ROS 2 definitions, so ROS 1 inputs can get the
    same ``/silm/`` channels in ROS 1 encoding.
    """
    if ros_version == 2:
        return ros2_typestore()
    store = new_typestore(ros_version)
    if ros_version == 1:
        types: dict[str, Any] = {}
        types.update(get_types_from_msg(_UUID_ROS1, "unique_identifier_msgs/msg/UUID"))
        for name, text in project_definitions(2).items():
            if name.startswith("autoware_perception_msgs/") and name not in store.types:
                # ROS 1 has no bounded sequences; on the wire they are plain ones anyway.
                types.update(get_types_from_msg(_BOUND.sub("[]", text), name))
        store.register(types)
    return store


def schema_text(store: Typestore, typename: str, ros_version: int) -> str:
    """Full definition text (main + ``MSG:`` dependency blocks) for an MCAP schema."""
    try:
        return msgdef_text(typename, ros_version)
    except Exception:  # types only the output store has (ROS 1 autoware)
        text, _ = store.generate_msgdef(typename, ros_version=ros_version)
        return text


class Builder:
    """Creates message objects of one typestore, defaulting omitted fields."""

    def __init__(self, store: Typestore) -> None:
        self.store = store
        self._defaults: dict[str, dict[str, Any]] = {}
        self._fields: dict[str, set[str]] = {}

    def has_field(self, typename: str, name: str) -> bool:
        """True when ``typename`` has a field ``name`` in this store."""
        if typename not in self._fields:
            self._fields[typename] = {f[0] for f in self.store.fielddefs[typename][1]}
        return name in self._fields[typename]

    def new(self, typename: str, **fields: Any) -> Any:
        """An instance of ``typename``; fields not given take zero/empty defaults."""
        defaults = self._defaults.get(typename)
        if defaults is None:
            defaults = self._defaults[typename] = {
                name: self._default(desc) for name, desc in self.store.fielddefs[typename][1]
            }
        if len(fields) != len(defaults):
            fields = {**defaults, **{k: v for k, v in fields.items() if k in defaults}}
        return self.store.types[typename](**fields)

    def _default(self, desc: tuple[Any, Any]) -> Any:
        kind, detail = desc
        if kind == Nodetype.BASE:
            base = detail[0]
            if base == "string":
                return ""
            return False if base == "bool" else (0.0 if base.startswith("float") else 0)
        if kind == Nodetype.NAME:
            return self.new(detail)
        sub, length = detail
        if sub[0] == Nodetype.BASE and sub[1][0] in _NUMPY:
            return np.zeros(length if kind == Nodetype.ARRAY else 0, dtype=_NUMPY[sub[1][0]])
        if kind == Nodetype.ARRAY:
            return [self._default(sub) for _ in range(length)]
        return []
