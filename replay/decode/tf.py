"""The TF tree of a log: static and dynamic transforms, looked up between frames at a stamp.

Every ``tf2_msgs/TFMessage`` edge is kept as parent → child with its full 3D
rigid transform (rotation matrix and translation: a point in the child frame
``p_child`` is ``R @ p_child + t`` in the parent frame). Static edges
(``/tf_static``, latched in ROS 1) hold one transform; dynamic edges hold a
bounded, time-ordered series, interpolated at a stamp (linear in translation,
spherical in rotation) and held beyond its ends (no extrapolation) for at most
``hold_s`` or 1.5 of its last interval, whichever is longer (a sparse edge,
e.g. ``map -> odom`` at 1 Hz, still serves the fast one below it); an edge
published once holds for ever. A lookup walks both frames up to their common ancestor, so
any two frames of one tree can be related, through any number of hops.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from replay.decode.objects import QUAT_NORM_TOLERANCE, stamp_ns
from tracking.types import FloatArray

MAX_HOPS = 32  # a deeper chain is a loop


@dataclass(frozen=True, slots=True)
class Rigid:
    """A rigid transform: ``p_parent = R @ p_child + t`` (m).

    Attributes:
        R: [3, 3] rotation, child → parent.
        t: [3] the child frame's origin in the parent frame (m).
    """

    R: FloatArray
    t: FloatArray

    @staticmethod
    def identity() -> Rigid:
        return Rigid(np.eye(3), np.zeros(3))

    @staticmethod
    def of(translation: Any, rotation: Any) -> Rigid:
        """From a ``geometry_msgs`` translation (Vector3/Point) and quaternion."""
        q = (float(rotation.x), float(rotation.y), float(rotation.z), float(rotation.w))
        t = (float(translation.x), float(translation.y), float(translation.z))
        return Rigid(quat_matrix(q), np.array(t))

    def compose(self, other: Rigid) -> Rigid:
        """self ∘ other (``other`` maps into self's child frame)."""
        return Rigid(self.R @ other.R, self.R @ other.t + self.t)

    def inverse(self) -> Rigid:
        return Rigid(self.R.T, -(self.R.T @ self.t))

    @property
    def yaw_rad(self) -> float:
        """Heading of the child's x axis in the parent's x-y plane."""
        return math.atan2(float(self.R[1, 0]), float(self.R[0, 0]))


def quat_matrix(q: tuple[float, float, float, float]) -> FloatArray:
    """[3, 3] rotation of the quaternion (x, y, z, w), normalised first.

    Raises:
        ValueError: its squared norm is not within ``QUAT_NORM_TOLERANCE`` of 1 (tf2 refuses
            such a transform too: a garbled or unset rotation, not a rounding error).
    """
    x, y, z, w = q
    n2 = x * x + y * y + z * z + w * w
    if not math.isfinite(n2) or abs(n2 - 1.0) > QUAT_NORM_TOLERANCE:
        raise ValueError(f"quaternion {q} is not a rotation")
    n = math.sqrt(n2)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _matrix_quat(R: FloatArray) -> FloatArray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    tr = float(R[0, 0] + R[1, 1] + R[2, 2])
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-12)) * 2.0
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = s / 4
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    return np.array(q, dtype=np.float64)


def _interpolate(a: Rigid, b: Rigid, u: float) -> Rigid:
    """The transform a fraction ``u`` of the way from ``a`` to ``b`` (slerp, lerp)."""
    qa, qb = _matrix_quat(a.R), _matrix_quat(b.R)
    dot = float(qa @ qb)
    if dot < 0.0:
        qb, dot = -qb, -dot
    if dot > 0.9995:
        q = qa + u * (qb - qa)
    else:
        th = math.acos(min(dot, 1.0))
        q = (math.sin((1 - u) * th) * qa + math.sin(u * th) * qb) / math.sin(th)
    x, y, z, w = (float(v) for v in q)
    return Rigid(quat_matrix((x, y, z, w)), a.t + u * (b.t - a.t))


class _Series:
    """The time-ordered transforms of one dynamic edge (bounded)."""

    __slots__ = ("parent", "t_ns", "tf")

    def __init__(self, parent: str) -> None:
        self.parent = parent
        self.t_ns: list[int] = []
        self.tf: list[Rigid] = []

    def add(self, t_ns: int, tf: Rigid, keep_ns: int) -> None:
        if self.t_ns and t_ns >= self.t_ns[-1]:
            if t_ns == self.t_ns[-1]:
                self.tf[-1] = tf
                return
            self.t_ns.append(t_ns)
            self.tf.append(tf)
        else:
            i = bisect.bisect_left(self.t_ns, t_ns)
            if i < len(self.t_ns) and self.t_ns[i] == t_ns:
                self.tf[i] = tf
                return
            self.t_ns.insert(i, t_ns)
            self.tf.insert(i, tf)
        cut = bisect.bisect_left(self.t_ns, self.t_ns[-1] - keep_ns)
        if cut > 256:  # amortise the shift; at least the newest stays
            del self.t_ns[:cut]
            del self.tf[:cut]

    def at(self, t_ns: int, hold_ns: int) -> Rigid | None:
        ts = self.t_ns
        i = bisect.bisect_left(ts, t_ns)
        if i < len(ts) and ts[i] == t_ns:
            return self.tf[i]
        if 0 < i < len(ts):
            t0, t1 = ts[i - 1], ts[i]
            return _interpolate(self.tf[i - 1], self.tf[i], (t_ns - t0) / (t1 - t0))
        if len(ts) == 1:  # published once (a map -> odom set at start-up): always
            return self.tf[0]
        if i == 0 and ts[0] - t_ns <= max(hold_ns, (ts[1] - ts[0]) * 3 // 2):
            return self.tf[0]
        if i == len(ts) and t_ns - ts[-1] <= max(hold_ns, (ts[-1] - ts[-2]) * 3 // 2):
            return self.tf[-1]
        return None


class TfTree:
    """Static and dynamic transforms of a log (see the module doc).

    Args:
        hold_s: a dynamic edge's first/last transform is used up to this long (or
            1.5 of the edge's interval there) before/after it; farther out a lookup fails.
        keep_s: dynamic transforms older than this behind an edge's newest are dropped.
    """

    def __init__(self, hold_s: float = 0.2, keep_s: float = 30.0) -> None:
        self._hold_ns = round(hold_s * 1e9)
        self._keep_ns = round(keep_s * 1e9)
        self._static: dict[str, tuple[str, Rigid]] = {}  # child -> (parent, T_parent<-child)
        self._dynamic: dict[str, _Series] = {}  # child -> series
        self.bad_transforms = 0  # non-finite or degenerate transforms (skipped)

    def add(self, msg: Any, static: bool = False) -> list[tuple[str, str, int]]:
        """Add one ``TFMessage``; returns its (parent, child, stamp ns) edges that were kept."""
        out: list[tuple[str, str, int]] = []
        for ts in msg.transforms:
            child = str(ts.child_frame_id).lstrip("/")
            parent = str(ts.header.frame_id).lstrip("/")
            if not child or not parent or child == parent:
                self.bad_transforms += 1
                continue
            try:
                tf = Rigid.of(ts.transform.translation, ts.transform.rotation)
            except ValueError:
                self.bad_transforms += 1
                continue
            if not np.isfinite(tf.t).all():
                self.bad_transforms += 1
                continue
            t_ns = stamp_ns(ts.header.stamp)
            if static:
                self._static[child] = (parent, tf)
            else:
                series = self._dynamic.get(child)
                if series is None or series.parent != parent:
                    series = self._dynamic[child] = _Series(parent)
                series.add(t_ns, tf, self._keep_ns)
            out.append((parent, child, t_ns))
        return out

    def frames(self) -> set[str]:
        """Every frame named by an edge."""
        names = set(self._static) | set(self._dynamic)
        names |= {p for p, _ in self._static.values()} | {s.parent for s in self._dynamic.values()}
        return names

    def parent(self, frame: str) -> tuple[str, bool] | None:
        """(parent, is the edge static) of ``frame``, or None for a root or unknown frame."""
        if frame in self._dynamic:
            return self._dynamic[frame].parent, False
        if frame in self._static:
            return self._static[frame][0], True
        return None

    def ancestors(self, frame: str) -> list[str]:
        """``frame``, its parent, … up to its root (loops cut)."""
        chain = [frame]
        while len(chain) <= MAX_HOPS:
            up = self.parent(chain[-1])
            if up is None or up[0] in chain:
                break
            chain.append(up[0])
        return chain

    def root(self, frame: str) -> str:
        """The root of ``frame``'s tree (``frame`` itself when TF does not name it)."""
        return self.ancestors(frame)[-1]

    def static_path(self, frame: str, ancestor: str) -> bool:
        """``ancestor`` is above ``frame`` through static edges only."""
        f = frame
        for _ in range(MAX_HOPS):
            if f == ancestor:
                return True
            up = self.parent(f)
            if up is None or not up[1]:
                return False
            f = up[0]
        return False

    def _to_ancestor(self, frame: str, ancestor: str, t_ns: int) -> Rigid | None:
        total = Rigid.identity()
        f = frame
        for _ in range(MAX_HOPS):
            if f == ancestor:
                return total
            if f in self._dynamic:
                series = self._dynamic[f]
                edge = series.at(t_ns, self._hold_ns)
                if edge is None:
                    return None
                f = series.parent
            elif f in self._static:
                f, edge = self._static[f]
            else:
                return None
            total = edge.compose(total)
        return None

    def lookup(self, target: str, source: str, t_ns: int) -> Rigid | None:
        """``T_target<-source`` at ``t_ns``, or None (not connected, or no transform then)."""
        if target == source:
            return Rigid.identity()
        up_src = self.ancestors(source)
        up_dst = set(self.ancestors(target))
        common = next((f for f in up_src if f in up_dst), None)
        if common is None:
            return None
        a = self._to_ancestor(source, common, t_ns)
        b = self._to_ancestor(target, common, t_ns)
        if a is None or b is None:
            return None
        return b.inverse().compose(a)
