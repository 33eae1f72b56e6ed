"""The ego's path from a log's TF (for logs whose ego pose is in ``/tf`` only, no odometry).

Static and dynamic transforms go into a :class:`~replay.decode.tf.TfTree`; the
ego (``base_link``) is then located in its TF root at every stamp of a dynamic
transform on its chain, as ``replay run`` locates it.
"""

from __future__ import annotations

from typing import Any

from replay.decode.placement import tf_ego_frame
from replay.decode.tf import TfTree


def ego_rows_from_tf(static: list[Any], dynamic: list[Any]) -> list[tuple[int, tuple[float, ...]]]:
    """[(stamp ns, (x, y, z, yaw))] of ``base_link`` in its TF root, from TFMessages."""
    tree = TfTree()
    for msg in static:
        tree.add(msg, static=True)
    stamps: set[int] = set()
    for msg in dynamic:
        stamps.update(t for _, _, t in tree.add(msg))
    ego = tf_ego_frame(tree)
    root = tree.root(ego)
    if root == ego:
        return []
    out: list[tuple[int, tuple[float, ...]]] = []
    for t_ns in sorted(stamps):
        tf = tree.lookup(root, ego, t_ns)
        if tf is not None:
            out.append((t_ns, (float(tf.t[0]), float(tf.t[1]), float(tf.t[2]), tf.yaw_rad)))
    return out
