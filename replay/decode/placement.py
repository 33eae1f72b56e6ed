"""Placing a log's detections and ego poses in one world frame, through its TF tree.

A log names its own frames: detections in a sensor frame (``velo_link``),
the ego frame (``base_link``) or the world (``map``, ``odom``, ``world``, …);
ego poses from odometry or TF in whatever root the recording uses. The
tracker works in two frames only — its world (``map``) and the ego's body
(``base_link``) — so every input is brought into one of them here:

- the **world frame** is the root of the ego frame's TF tree (TF ego), or the
  odometry's ``header.frame_id`` (odometry ego), chosen once before the run
  (:func:`probe_frames`) and named in ``replay info`` and the run summary;
- a detection in the world frame goes to the tracker as ``map``; one in the
  ego frame as ``base_link`` (moved with the ego pose by the tracker);
- one in any other frame is moved through TF at its stamp: into the world
  (full 3D, any number of static and dynamic hops) when the ego comes from
  TF or the frame hangs off the world, else into the ego frame when static
  edges join them (a sensor on an odometry-tracked vehicle).

Whatever cannot be placed is counted per frame with the reason; the run and
``replay info`` turn a large share of it into a loud problem. The choice of the world
frame, and what a probe of the log makes of its frames, are in
:mod:`replay.decode.frame_probe`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from replay.decode.ground_truth import GtColumns, GtFrame
from replay.decode.tf import Rigid, TfTree
from tracking.ingest import DetectionColumns, KeypointBlock
from tracking.store import KP_FLAG, KP_NONE, KP_XYZ
from tracking.types import NUM_KEYPOINTS, DetectionFrame, EgoPose, Keypoints

TRACKER_WORLD = "map"  # the tracker's world frame name (TrackerConfig.map_frame)
TRACKER_BODY = "base_link"  # the tracker's body frame name (TrackerConfig.body_frames)
EGO_FRAME = "base_link"  # the ego frame located through TF
EGO_FRAMES = ("base_link", "base_footprint", "ego_vehicle", "vehicle", "imu_link")
"""Ego frames looked for in TF, in order, when the log names no ``base_link``."""


def tf_ego_frame(tree: TfTree) -> str:
    """The ego frame of a log whose ego comes from TF: the first of :data:`EGO_FRAMES` that
    its TF names (``base_link`` when it names none)."""
    names = tree.frames()
    return next((f for f in EGO_FRAMES if f in names), EGO_FRAME)


UNPLACED_SHARE = 0.5  # a run that cannot place more than this share of detections fails

Frame = DetectionFrame | DetectionColumns


@dataclass
class FrameCount:
    """What happened to the detections of one frame id."""

    detections: int = 0
    placed: int = 0
    how: str = ""  # "world", "ego", "tf -> world", "static tf -> ego"
    reason: str = ""  # why some were not placed (the first reason seen)

    def as_dict(self) -> dict[str, Any]:
        return {
            "detections": self.detections,
            "placed": self.placed,
            "how": self.how,
            "reason": self.reason,
        }


@dataclass
class Placement:
    """Moves detections and ego poses into the tracker's frames (see the module doc).

    Attributes:
        tree: the log's TF tree (fed by the run).
        world: the chosen world frame.
        ego_frame: the ego's frame (odometry ``child_frame_id`` or ``base_link``).
        ego_from_tf: the ego pose comes from TF (so TF reaches the world from the ego).
        ego_chain: the ego frame and its TF ancestors below the world (their
            dynamic transforms move the ego).
        frames: per detection frame id, what was placed and how.
        wrong_frame_poses: ego poses in a frame that could not be related to the world.
    """

    tree: TfTree
    world: str
    ego_frame: str = EGO_FRAME
    ego_from_tf: bool = False
    ego_chain: list[str] = field(default_factory=list)
    frames: dict[str, FrameCount] = field(default_factory=dict)
    wrong_frame_poses: int = 0
    poses: int = 0
    gt_unplaced: dict[str, int] = field(default_factory=dict)  # frame -> GT messages left out

    # ------------------------------------------------------------------ poses
    def pose(self, pose: EgoPose) -> EgoPose | None:
        """The ego pose in the tracker's frames, or None (counted) when it cannot be."""
        self.poses += 1
        src = pose.frame_id.lstrip("/") or self.world
        if src == self.world:
            return _relabel(pose)
        to_world = self.tree.lookup(self.world, src, pose.t_ns)
        if to_world is None:
            self.wrong_frame_poses += 1
            return None
        p = to_world.R @ np.array([pose.x_m, pose.y_m, pose.z_m]) + to_world.t
        yaw = pose.yaw_rad + to_world.yaw_rad
        v = None
        if pose.vx_mps is not None and pose.vy_mps is not None:
            v = to_world.R[:2, :2] @ np.array([pose.vx_mps, pose.vy_mps])
        return EgoPose(
            t_ns=pose.t_ns,
            x_m=float(p[0]),
            y_m=float(p[1]),
            z_m=float(p[2]),
            yaw_rad=math.atan2(math.sin(yaw), math.cos(yaw)),
            frame_id=TRACKER_WORLD,
            child_frame_id=TRACKER_BODY,
            vx_mps=None if v is None else float(v[0]),
            vy_mps=None if v is None else float(v[1]),
        )

    def tf_pose(self, t_ns: int) -> EgoPose | None:
        """The ego frame's pose in the world from TF at ``t_ns`` (tracker frames), or None."""
        tf = self.tree.lookup(self.world, self.ego_frame, t_ns)
        if tf is None:
            return None
        return EgoPose(
            t_ns=t_ns,
            x_m=float(tf.t[0]),
            y_m=float(tf.t[1]),
            z_m=float(tf.t[2]),
            yaw_rad=tf.yaw_rad,
            frame_id=TRACKER_WORLD,
            child_frame_id=TRACKER_BODY,
        )

    # ----------------------------------------------------------- ground truth
    def ground_truth(self, frame: GtFrame | GtColumns) -> GtFrame | GtColumns | None:
        """A ground-truth message in the world frame (moved through TF at its stamp, in the
        plane), or None (counted per frame) when TF does not relate its frame to the world."""
        name = frame.frame_id.lstrip("/") or self.world
        if name == self.world:
            return frame
        tf = self.tree.lookup(self.world, name, frame.t_ns)
        if tf is None:
            self.gt_unplaced[name] = self.gt_unplaced.get(name, 0) + 1
            return None
        cols = frame if isinstance(frame, GtColumns) else GtColumns.of(frame)
        # frame -> world, in the ground plane (ground truth carries x, y only)
        xy = cols.xy @ tf.R[:2, :2].T + tf.t[:2]
        return cols._replace(frame_id=self.world, xy=xy)

    # ------------------------------------------------------------- detections
    def frame(self, frame: Frame) -> Frame:
        """The frame with every detection it can place in ``map`` or ``base_link``.

        Detections that cannot be placed keep their frame id (the tracker counts
        and skips them as ``unknown_frame_detections``); they are counted here too.
        """
        ids = (
            frame.frame_ids
            if isinstance(frame, DetectionColumns)
            else [d.frame_id for d in frame.detections]
        )
        if not ids:
            return frame
        names = set(ids)
        if len(names) == 1:
            (name,) = names
            plain = self._plain(name)
            if plain is not None:  # world or ego: relabel only
                self._count(name, len(ids), len(ids), plain[1], "")
                if isinstance(frame, DetectionColumns):
                    frame.frame_ids = [plain[0]] * len(ids)
                    return frame
                cols = DetectionColumns.of(frame)
                cols.frame_ids = [plain[0]] * len(ids)
                return cols
        cols = frame if isinstance(frame, DetectionColumns) else DetectionColumns.of(frame)
        out_ids = list(cols.frame_ids)
        for name in names:
            rows = [i for i, f in enumerate(cols.frame_ids) if f == name]
            target, how, why = self._target(name, cols.t_ns)
            if target is None:
                self._count(name, len(rows), 0, how, why)
                continue
            if isinstance(target, Rigid):
                _move(cols, rows, target)
                label = TRACKER_WORLD if how.endswith("world") else TRACKER_BODY
            else:
                label = target
            for i in rows:
                out_ids[i] = label
            self._count(name, len(rows), len(rows), how, "")
        cols.frame_ids = out_ids
        return cols

    def _plain(self, name: str) -> tuple[str, str] | None:
        name = name.lstrip("/")
        if name == self.world:
            return TRACKER_WORLD, "world"
        if name == self.ego_frame:
            return TRACKER_BODY, "ego"
        return None

    def _target(self, name: str, t_ns: int) -> tuple[Rigid | str | None, str, str]:
        """(transform into the world or ego frame, or a plain label; how; why not)."""
        plain = self._plain(name)
        if plain is not None:
            return plain[0], plain[1], ""
        frame = name.lstrip("/")
        tree = self.tree
        names = tree.frames()
        if frame not in names:
            return None, "", f"frame {frame!r} is not in the log's TF (no /tf, /tf_static edge)"
        if not self.ego_from_tf and tree.static_path(frame, self.ego_frame):
            tf = tree.lookup(self.ego_frame, frame, t_ns)
            if tf is not None:
                return tf, "static tf -> ego", ""
        if self.world not in names and not self.ego_from_tf:
            root = tree.root(frame)
            return (
                None,
                "",
                (
                    f"frame {frame!r} joins no frame of the ego (its TF root is "
                    f"{root!r}; the world is {self.world!r})"
                ),
            )
        tf = tree.lookup(self.world, frame, t_ns)
        if tf is not None:
            return tf, "tf -> world", ""
        if tree.root(frame) != tree.root(self.world):
            return (
                None,
                "",
                (
                    f"frame {frame!r} is not connected to the world frame "
                    f"{self.world!r} (its TF root is {tree.root(frame)!r})"
                ),
            )
        return None, "", f"no transform {self.world} <- {frame} within 0.2 s of the stamp"

    def _count(self, name: str, n: int, placed: int, how: str, why: str) -> None:
        c = self.frames.get(name)
        if c is None:
            c = self.frames[name] = FrameCount()
        c.detections += n
        c.placed += placed
        c.how = c.how or how
        c.reason = c.reason or why

    # ---------------------------------------------------------------- report
    def unplaced(self) -> int:
        return sum(c.detections - c.placed for c in self.frames.values())

    def detections(self) -> int:
        return sum(c.detections for c in self.frames.values())

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the frames chosen and what happened per detection frame."""
        return {
            "world_frame": self.world,
            "ego_frame": self.ego_frame,
            "ego_from": "tf" if self.ego_from_tf else "odometry",
            "detection_frames": {k: v.as_dict() for k, v in sorted(self.frames.items())},
            "unplaced_detections": self.unplaced(),
            "wrong_frame_poses": self.wrong_frame_poses,
            "bad_transforms": self.tree.bad_transforms,
            "unplaced_ground_truth_messages": dict(self.gt_unplaced),
        }

    def problem(self) -> str | None:
        """Why most detections could not be placed, or None."""
        total = self.detections()
        bad = self.unplaced()
        if total == 0 or bad <= UNPLACED_SHARE * total:
            return None
        reasons = "; ".join(
            f"{name}: {c.detections - c.placed} of {c.detections} ({c.reason})"
            for name, c in sorted(self.frames.items())
            if c.placed < c.detections
        )
        return (
            f"{bad} of {total} detections ({100.0 * bad / total:.0f} %) could not be "
            f"placed in the world frame {self.world!r}: {reasons}"
        )


def _relabel(pose: EgoPose) -> EgoPose:
    if pose.frame_id == TRACKER_WORLD and pose.child_frame_id == TRACKER_BODY:
        return pose
    return EgoPose(
        t_ns=pose.t_ns,
        x_m=pose.x_m,
        y_m=pose.y_m,
        z_m=pose.z_m,
        yaw_rad=pose.yaw_rad,
        frame_id=TRACKER_WORLD,
        child_frame_id=TRACKER_BODY,
        vx_mps=pose.vx_mps,
        vy_mps=pose.vy_mps,
    )


def _move(cols: DetectionColumns, rows: list[int], tf: Rigid) -> None:
    """Move ``rows`` of ``cols`` (positions, headings, keypoints) by ``tf``, in place."""
    idx = np.asarray(rows, dtype=np.intp)
    v = cols.vals
    # source frame -> target frame: p' = R p + t; the heading's direction rotated and
    # projected on the target's ground plane
    v[idx, :3] = v[idx, :3] @ tf.R.T + tf.t
    yaw = v[idx, 3]
    head = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1) @ tf.R.T
    v[idx, 3] = np.arctan2(head[:, 1], head[:, 0])
    kps = cols.keypoints
    if isinstance(kps, KeypointBlock):
        block = kps.rows
        has = idx[block[idx, KP_FLAG - KP_XYZ] != KP_NONE]
        if len(has):
            pts = block[has, : 3 * NUM_KEYPOINTS].reshape(len(has), NUM_KEYPOINTS, 3)
            block[has, : 3 * NUM_KEYPOINTS] = (pts @ tf.R.T + tf.t).reshape(len(has), -1)
        return
    new = list(kps)
    for i in rows:
        kp = new[i]
        if kp is not None:
            new[i] = Keypoints(kp.xyz_m @ tf.R.T + tf.t, kp.confidence, kp.derived)
    cols.keypoints = new
