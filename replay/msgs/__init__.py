"""Message definitions of the project and the rosbags typestores that hold them.

The ``.msg`` files under ``replay/msgs/defs/`` are the ROS 2 flavour of the
ecosystem types the project reads and writes (``autoware_perception_msgs``,
``vision_msgs`` ROS 2), of its own ``silm_msgs`` package, and the ROS 2 Humble
base types these and the ego roles, the ``/silm/`` outputs and the generator
need (``std_msgs``, ``geometry_msgs``, ``nav_msgs``, ``tf2_msgs``,
``sensor_msgs``, ``visualization_msgs`` … exactly as rosbags' Humble store
defines them). ``defs/ros1/`` holds the ROS 1 set (``vision_msgs`` Noetic with
integer ids, ``tf2_msgs``, ``silm_msgs``). Type names use the ``pkg/msg/Type``
form everywhere.

The ROS 2 store (:class:`ProjectTypestore`) is built from these files alone;
it loads rosbags' Humble store (an import of 0.05-0.1 s of CPU) only the
first time a type outside them is asked for, and answers every lookup as
``Stores.ROS2_HUMBLE`` plus the project definitions did before.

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

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from rosbags.interfaces.typing import Typesdict
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_typestore
from rosbags.typesys import get_types_from_msg as _types_from_msg
from rosbags.typesys.store import Typestore

from replay import ReplayError

if TYPE_CHECKING:
    from _collections_abc import dict_items, dict_keys, dict_values

__all__ = [
    "DEFS_DIR",
    "MessageDefinitionError",
    "ProjectTypestore",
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

FULL_ROS2_STORE = Stores.ROS2_HUMBLE
"""The rosbags store a :class:`ProjectTypestore` completes itself from."""

_V = TypeVar("_V")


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
    """The ``.msg`` texts the project ships for one ROS version.

    For ROS 2 these include the Humble base types the project's types need
    (``std_msgs/msg/Header`` …), so a store of them alone is self-contained.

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


@cache
def _project_types(ros_version: int) -> Typesdict:
    """:func:`project_definitions` parsed once (``register`` copies what it keeps)."""
    return _parse(project_definitions(ros_version))


class _Completing(dict[str, _V]):
    """``types`` / ``fielddefs`` of a :class:`ProjectTypestore`: a miss completes the store.

    A name lookup that misses (``[]``, ``in``, ``get``) and any listing
    (iteration, ``keys`` …, ``len``) first ask the store to add every type it
    lacks; adding, replacing and removing entries are plain dict operations.
    """

    def __init__(self, store: ProjectTypestore) -> None:
        super().__init__()
        self._store = store

    def __missing__(self, key: str) -> _V:
        if self._store.complete():
            return self[key]
        raise KeyError(key)

    def __contains__(self, key: object) -> bool:
        return super().__contains__(key) or (self._store.complete() and super().__contains__(key))

    def get(self, key: str, default: Any = None) -> Any:
        if not super().__contains__(key):
            self._store.complete()
        return super().get(key, default)

    def __iter__(self) -> Iterator[str]:
        self._store.complete()
        return super().__iter__()

    def __len__(self) -> int:
        self._store.complete()
        return super().__len__()

    def keys(self) -> dict_keys[str, _V]:
        self._store.complete()
        return super().keys()

    def values(self) -> dict_values[str, _V]:
        self._store.complete()
        return super().values()

    def items(self) -> dict_items[str, _V]:
        self._store.complete()
        return super().items()


class ProjectTypestore(Typestore):
    """The project's ROS 2 types, and every other ROS 2 Humble type on first use.

    Built from ``Stores.EMPTY`` and the shipped ROS 2 definitions
    (:func:`project_definitions`), without importing rosbags' Humble store.
    The first time it is asked for a type it lacks (a lookup in ``types`` or
    ``fielddefs``, a (de)serialisation, a schema text), for a listing of its
    types, or to register a type it lacks, it adds every type of
    :data:`FULL_ROS2_STORE` it lacks (:meth:`complete`). Either way it answers
    every lookup as ``Stores.ROS2_HUMBLE`` plus the project definitions does.
    """

    def __init__(self) -> None:
        super().__init__()
        self._lock = threading.Lock()
        self._may_complete = False  # not while it is built or registers its own names
        self._completed = False
        self._own: frozenset[str] = frozenset()
        empty = get_typestore(Stores.EMPTY)
        fielddefs: _Completing[Any] = _Completing(self)
        types: _Completing[Any] = _Completing(self)
        fielddefs.update(empty.fielddefs)
        types.update(empty.types)
        self.fielddefs, self.types = fielddefs, types
        try:
            self.register(_project_types(2))
        except TypesysError as err:
            raise MessageDefinitionError(f"Could not register project definitions: {err}") from None
        self._own = frozenset(dict.keys(fielddefs))  # the names it was built with
        self._may_complete = True

    @property
    def is_complete(self) -> bool:
        """True once the full store's types were added."""
        return self._completed

    def complete(self) -> bool:
        """Add every type of :data:`FULL_ROS2_STORE` this store was not built with.

        Returns:
            True when types were added now (False: done before, or not now).
        """
        with self._lock:
            if self._completed or not self._may_complete:
                return False
            full = get_typestore(FULL_ROS2_STORE)
            for name in full.fielddefs.keys() - self._own:
                dict.__setitem__(self.fielddefs, name, full.fielddefs[name])
                dict.__setitem__(self.types, name, full.types[name])
            self._completed = True
            return True

    @contextmanager
    def _plain(self) -> Iterator[None]:
        """Misses and listings stay misses and listings of what is there."""
        may, self._may_complete = self._may_complete, False
        try:
            yield
        finally:
            self._may_complete = may

    def register(self, typs: Typesdict) -> None:
        """Register types (see ``Typestore.register``).

        A name the store was not built with completes it first, so that the
        types are checked against, and kept like, the full store's.
        """
        if not typs.keys() <= self._own:
            self.complete()
        with self._plain():
            super().register(typs)


_CACHED: list[Typestore] = []  # the stores of ros2_typestore() / ros1_typestore()


def new_typestore(ros_version: int = 2) -> Typestore:
    """A fresh (uncached) typestore with the project definitions registered.

    Args:
        ros_version: 2 for a :class:`ProjectTypestore` (the ROS 2 defs, completed
            from ``Stores.ROS2_HUMBLE`` on first need), 1 for
            ``Stores.ROS1_NOETIC`` + ROS 1 defs.

    Returns:
        A typestore the caller may change (e.g. with :func:`register_log_definitions`).
    """
    _defs_root(ros_version)  # validates ros_version
    if ros_version == 2:
        return ProjectTypestore()
    store = get_typestore(Stores.ROS1_NOETIC)
    try:
        store.register(_project_types(1))
    except TypesysError as err:
        raise MessageDefinitionError(f"Could not register project definitions: {err}") from None
    return store


@cache
def ros2_typestore() -> Typestore:
    """The project's ROS 2 store: ``Stores.ROS2_HUMBLE`` plus every project definition.

    A :class:`ProjectTypestore` (cached; do not modify): it imports the Humble
    store only when a type outside the project's definitions is asked for.
    """
    store = new_typestore(2)
    _CACHED.append(store)
    return store


@cache
def ros1_typestore() -> Typestore:
    """``Stores.ROS1_NOETIC`` plus the ROS 1 project definitions (cached; do not modify)."""
    store = new_typestore(1)
    _CACHED.append(store)
    return store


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
    if any(store is cached for cached in _CACHED):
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
