"""What a run would make of a log's frames: the world frame chosen and where detections go.

:func:`choose_world` picks the world frame from the TF tree (or the odometry) and
:func:`probe` describes how the first detections' frames would be placed, as a
:class:`FrameProbe` (``replay info``, and the run's choice); the log itself is read by
:mod:`replay.decode.probe`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from replay.decode.placement import UNPLACED_SHARE, Placement
from replay.decode.tf import TfTree


@dataclass
class FrameProbe:
    """The frames of a log as a run would use them (``replay info``, and the run's choice).

    Attributes:
        world: the world frame chosen (None: none could be found).
        ego_frame: the ego frame.
        ego_from_tf: the ego pose comes from TF.
        tf_frames: every frame TF names, with its parent (None for a root).
        detection_frames: frame ids of the first detection messages, with their counts.
        placement: how those would be placed (frame → how or the reason not).
        ego_chain: the ego frame and its TF ancestors below the world.
        note: how the world frame was chosen.
    """

    world: str | None
    ego_frame: str
    ego_from_tf: bool
    tf_frames: dict[str, str | None] = field(default_factory=dict)
    detection_frames: dict[str, int] = field(default_factory=dict)
    placement: dict[str, str] = field(default_factory=dict)
    ego_chain: list[str] = field(default_factory=list)
    note: str = ""

    def problem(self) -> str | None:
        """Why a run could not place the detections seen, or None."""
        if self.world is None:
            return self.note
        total = sum(self.detection_frames.values())
        bad = {
            f: n
            for f, n in self.detection_frames.items()
            if self.placement.get(f, "").startswith("not placed")
        }
        if total == 0 or sum(bad.values()) <= UNPLACED_SHARE * total:
            return None
        why = "; ".join(f"{f}: {self.placement[f]}" for f in sorted(bad))
        return (
            f"{sum(bad.values())} of the first {total} detections cannot be placed in the "
            f"world frame {self.world!r}: {why}"
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "world_frame": self.world,
            "ego_frame": self.ego_frame,
            "ego_from": "tf" if self.ego_from_tf else "odometry",
            "tf_frames": self.tf_frames,
            "detection_frames": self.detection_frames,
            "placement": self.placement,
            "note": self.note,
        }


def choose_world(
    tree: TfTree, ego_frame: str, ego_from_tf: bool, odometry_frame: str | None
) -> tuple[str | None, str]:
    """(world frame, how it was chosen): the TF root of the ego, or the odometry's frame."""
    if not ego_from_tf:
        if odometry_frame is None:
            return None, "no odometry message to take the world frame from"
        return odometry_frame, f"the odometry's header frame {odometry_frame!r}"
    if ego_frame not in tree.frames():
        named = ", ".join(sorted(tree.frames())) or "none"
        return None, (
            f"TF never names the ego frame {ego_frame!r} (frames: {named}); "
            "the ego pose cannot be found"
        )
    root = tree.root(ego_frame)
    if root == ego_frame:
        return None, f"TF has no parent of the ego frame {ego_frame!r}: no world frame"
    chain = " -> ".join(reversed(tree.ancestors(ego_frame)))
    return root, f"the TF root of {ego_frame!r} ({chain})"


def probe(
    tree: TfTree,
    world: str | None,
    ego_frame: str,
    ego_from_tf: bool,
    detection_frames: dict[str, int],
    stamps: dict[str, int],
    note: str,
) -> FrameProbe:
    """Describe how the first detections' frames would be placed."""
    fp = FrameProbe(world, ego_frame, ego_from_tf, note=note)
    for f in sorted(tree.frames()):
        up = tree.parent(f)
        fp.tf_frames[f] = None if up is None else f"{up[0]} ({'static' if up[1] else 'dynamic'})"
    fp.detection_frames = dict(detection_frames)
    if world is None:
        return fp
    chain = tree.ancestors(ego_frame)
    fp.ego_chain = chain[: chain.index(world)] if world in chain else [ego_frame]
    pl = Placement(tree, world, ego_frame, ego_from_tf)
    for f in detection_frames:
        target, how, why = pl._target(f, stamps.get(f, 0))
        fp.placement[f] = how if target is not None else f"not placed: {why}"
    return fp
