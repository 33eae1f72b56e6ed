"""Message definitions of the project and the rosbags typestores that hold them.

The ``.msg`` files under ``replay/msgs/defs/`` are the ROS 2 flavour of the
ecosystem types the project reads and writes (``autoware_perception_msgs``,
``vision_msgs`` ROS 2) and of its own ``silm_msgs`` package; ``defs/ros1/``
holds the ROS 1 set (``vision_msgs`` Noetic with integer ids, ``tf2_msgs``,
``silm_msgs``). Type names use the ``pkg/msg/Type`` form everywhere.

Typical use::

    from replay.msgs import ros2_typestore, msgdef_text
    store = ros2_typestore()
    raw = store.serialize_cdr(msg, "silm_msgs/msg/KeypointsArray")
    schema = msgdef_text("silm_msgs/msg/KeypointsArray", ros_version=2)

The cached stores must not be changed; to add the definitions a log carries,
take a private copy with :func:`new_typestore` and call
:func:`register_log_definitions` on it (the log's definitions win).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from rosbags.interfaces.typing import Typesdict
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_typestore
from rosbags.typesys import get_types_from_msg as _types_from_msg
from rosbags.typesys.store import Typestore

from replay import ReplayError

__all__ = [
    "DEFS_DIR",
    "MessageDefinitionError",
    "Typestore",
    "msgdef_text",
    "new_typestore",
    "project_definitions",
    "register_log_definitions",
    "ros1_md5sum",
    "ros1_typestore",
    "ros2_typestore",
]

DEFS_DIR = Path(__file__).resolve().parent / "defs"
"""Root of the ``.msg`` files: ``<pkg>/msg/<Type>.msg`` (ROS 2), ``ros1/<pkg>/msg/<Type>.msg``."""


class MessageDefinitionError(ReplayError):
    """A message definition could not be parsed, registered or rendered."""


def _defs_root(ros_version: int) -> Path:
    if ros_version == 2:
        return DEFS_DIR
    if ros_version == 1:
        return DEFS_DIR / "ros1"
    raise ValueError(f"ros_version must be 1 or 2, got {ros_version}")


@cache
def project_definitions(ros_version: int) -> dict[str, str]:
    """The project's own ``.msg`` texts for one ROS version.

    Args:
        ros_version: 1 or 2.

    Returns:
        Type name (``pkg/msg/Type``) → definition text, sorted by name.
    """
    root = _defs_root(ros_version)
    out: dict[str, str] = {}
    for path in sorted(root.glob("*/msg/*.msg")):
        out[f"{path.parents[1].name}/msg/{path.stem}"] = path.read_text()
    return out


def _parse(defs: dict[str, str]) -> Typesdict:
    types: Typesdict = {}
    for name, text in defs.items():
        try:
            types.update(_types_from_msg(text, name))
        except Exception as err:  # rosbags raises several parser errors
            raise MessageDefinitionError(f"Could not parse definition of {name}: {err}") from None
    return types


def new_typestore(ros_version: int = 2) -> Typestore:
    """A fresh (uncached) typestore with the project definitions registered.

    Args:
        ros_version: 2 for ``Stores.ROS2_HUMBLE`` + ROS 2 defs, 1 for
            ``Stores.ROS1_NOETIC`` + ROS 1 defs.

    Returns:
        A typestore the caller may change (e.g. with :func:`register_log_definitions`).
    """
    base = Stores.ROS2_HUMBLE if ros_version == 2 else Stores.ROS1_NOETIC
    _defs_root(ros_version)  # validates ros_version
    store = get_typestore(base)
    try:
        store.register(_parse(project_definitions(ros_version)))
    except TypesysError as err:
        raise MessageDefinitionError(f"Could not register project definitions: {err}") from None
    return store


@cache
def ros2_typestore() -> Typestore:
    """``Stores.ROS2_HUMBLE`` plus every project definition (cached; do not modify)."""
    return new_typestore(2)


@cache
def ros1_typestore() -> Typestore:
    """``Stores.ROS1_NOETIC`` plus the ROS 1 project definitions (cached; do not modify)."""
    return new_typestore(1)


@cache
def msgdef_text(typename: str, ros_version: int = 2) -> str:
    """Full definition text of a type, as an MCAP schema or ROS 1 connection carries it.

    The main definition comes first, then one ``====…\\nMSG: pkg/Type\\n<def>``
    block per dependency (``ros2msg`` / ``ros1msg`` schema encoding). In the
    ROS 1 text, ``builtin_interfaces`` Time/Duration appear as ``time``/``duration``.

    Args:
        typename: ``pkg/msg/Type``.
        ros_version: 1 or 2.

    Raises:
        MessageDefinitionError: the type is unknown to the project typestore.
    """
    store = ros2_typestore() if ros_version == 2 else ros1_typestore()
    try:
        text, _ = store.generate_msgdef(typename, ros_version=ros_version)
    except TypesysError as err:
        raise MessageDefinitionError(f"No definition for {typename}: {err}") from None
    return text


def ros1_md5sum(typename: str) -> str:
    """ROS 1 md5sum of a type in :func:`ros1_typestore` (for ``.bag`` connections)."""
    try:
        return ros1_typestore().generate_msgdef(typename, ros_version=1)[1]
    except TypesysError as err:
        raise MessageDefinitionError(f"No definition for {typename}: {err}") from None


def _forget(store: Typestore, names: set[str]) -> None:
    for name in names:
        store.fielddefs.pop(name, None)
        store.types.pop(name, None)
    store.cache.clear()  # dependants' compiled serialisers may refer to the old types


def register_log_definitions(
    store: Typestore, defs: dict[str, str], encoding: str = "ros2msg"
) -> list[str]:
    """Register the definitions a log carries; where they differ from the store's, they win.

    Args:
        store: a store from :func:`new_typestore` (never a cached one).
        defs: type name (``pkg/msg/Type`` or ``pkg/Type``) → definition text as
            the log carries it (an MCAP schema or a ROS 1 connection's
            ``message_definition``, dependencies included).
        encoding: ``ros2msg``, ``ros1msg`` or ``ros2idl``.

    Returns:
        Sorted names of the types whose definition was replaced.

    Raises:
        MessageDefinitionError: a definition does not parse or register.
    """
    if store is ros2_typestore() or store is ros1_typestore():
        raise MessageDefinitionError("register_log_definitions needs a store from new_typestore()")
    parsed: Typesdict = {}
    for name, text in defs.items():
        full = name if "/msg/" in name else name.replace("/", "/msg/", 1)
        try:
            parsed.update(
                get_types_from_idl(text) if encoding == "ros2idl" else _types_from_msg(text, full)
            )
        except Exception as err:  # rosbags raises several parser errors
            msg = f"Could not parse log definition of {name}: {err}"
            raise MessageDefinitionError(msg) from None
    changed = set()
    for name, (_, fields) in parsed.items():
        have = store.fielddefs.get(name)
        if have is not None and [(f[0].lower(), f[1]) for f in have[1]] != [
            (f[0].lower(), f[1]) for f in fields
        ]:
            changed.add(name)
    _forget(store, changed)
    try:
        store.register(parsed)
    except TypesysError as err:
        raise MessageDefinitionError(f"Could not register log definitions: {err}") from None
    return sorted(changed)
