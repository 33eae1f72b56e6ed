"""Read-only ``AgentHistory`` values built from arrays as they are (no checks, no copies)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from tracking.types import AgentClass, AgentHistory, BoolArray, FloatArray


def frozen_histories(
    track_ids: Sequence[int],
    classes: Sequence[AgentClass],
    t_ns: Sequence[int],
    dt_s: Sequence[float],
    xy: FloatArray,
    vel: FloatArray,
    yaw: FloatArray,
    valid: BoolArray,
    kp_xyz: FloatArray,
    kp_conf: FloatArray,
    size: FloatArray,
    derived: Sequence[bool],
    labels: Sequence[int | None] | None = None,
) -> list[AgentHistory]:
    """N histories whose arrays are read-only views of the [N, ...] arrays given.

    ``labels``: the fine label of each history (``AgentHistory.label``; None: all None).

    The arrays must have ``AgentHistory``'s shapes with a leading agent axis (xy [N, T, 2],
    vel [N, T, 2], yaw [N, T], valid [N, T] bool, kp_xyz [N, T, 9, 3], kp_conf [N, T, 9],
    size [N, 3], float64): they are not checked or copied, and are made read-only.
    """
    arrays = (xy, vel, yaw, valid, kp_xyz, kp_conf, size)
    for a in arrays:
        a.setflags(write=False)  # each history's arrays are read-only views of these
    labs = [None] * len(track_ids) if labels is None else labels
    return [
        frozen_history(*row)
        for row in zip(track_ids, classes, t_ns, dt_s, *arrays, derived, labs, strict=True)
    ]


def frozen_history(
    track_id: int,
    agent_class: AgentClass,
    t_ns: int,
    dt_s: float,
    xy: FloatArray,
    vel: FloatArray,
    yaw: FloatArray,
    valid: BoolArray,
    kp_xyz: FloatArray,
    kp_conf: FloatArray,
    size: FloatArray,
    derived: bool,
    label: int | None = None,
) -> AgentHistory:
    """An ``AgentHistory`` of read-only arrays with the right shapes and dtypes, as they are.

    The fields are set through their slots' descriptors, as ``object.__setattr__`` would
    (the frozen class refuses plain assignment); ``__post_init__`` is not run.
    """
    h = _new(AgentHistory)
    _SET_ID(h, track_id)
    _SET_CLASS(h, agent_class)
    _SET_T(h, t_ns)
    _SET_DT(h, dt_s)
    _SET_XY(h, xy)
    _SET_VEL(h, vel)
    _SET_YAW(h, yaw)
    _SET_VALID(h, valid)
    _SET_KP_XYZ(h, kp_xyz)
    _SET_KP_CONF(h, kp_conf)
    _SET_SIZE(h, size)
    _SET_DERIVED(h, derived)
    _SET_LABEL(h, label)
    return h


def _setter(name: str) -> Callable[[AgentHistory, object], None]:
    return AgentHistory.__dict__[name].__set__


_new = object.__new__
_SET_ID, _SET_CLASS, _SET_T, _SET_DT = map(_setter, ("track_id", "agent_class", "t_ns", "dt_s"))
_SET_XY, _SET_VEL, _SET_YAW, _SET_VALID = map(_setter, ("xy_m", "vel_mps", "yaw_rad", "valid"))
_SET_KP_XYZ, _SET_KP_CONF = _setter("keypoints_xyz_m"), _setter("keypoints_conf")
_SET_SIZE, _SET_DERIVED = _setter("size_m"), _setter("keypoints_derived")
_SET_LABEL = _setter("label")
