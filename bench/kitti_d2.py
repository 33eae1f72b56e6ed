"""Protocol D2 data: KITTI ground truth with the devkit's fields, PointRCNN detections, 3D IoU.

Loaders for :mod:`tracking_d2` (the frames and poses of :mod:`tracking_kitti`):

* ground truth per frame: ``label_02`` boxes of the evaluated classes (Car = Car + Van,
  Pedestrian, Cyclist; the ``Person`` (sitting) rows kept as ``kind`` for the devkit
  rules) in ``map``, with truncation, occlusion and 2D box height, and the frame's
  DontCare 2D boxes;
* detections per frame: ``pointrcnn/<Class>/SSSS.txt`` moved into ``base_link`` exactly as
  the labels are, with the score turned into a probability ``1 / (1 + exp(-raw))`` (what
  the KITTI logs carry, so that thresholds mean the same as in ``replay run``);
* boxes of the tracker's output projected into image 2 (``P2``) for the devkit rules;
* 3D IoU of boxes in ``map``: rotated ground-plane overlap times the height overlap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tracking_kitti as tk

from tracking.ingest import DetectionColumns
from tracking.types import AgentClass

EVAL_CLASSES = (AgentClass.VEHICLE, AgentClass.PEDESTRIAN, AgentClass.CYCLIST)
CLASS_NAMES = {
    AgentClass.VEHICLE: "Car",
    AgentClass.PEDESTRIAN: "Pedestrian",
    AgentClass.CYCLIST: "Cyclist",
}
GT_KINDS = {
    "Car": AgentClass.VEHICLE,
    "Van": AgentClass.VEHICLE,
    "Pedestrian": AgentClass.PEDESTRIAN,
    "Person": AgentClass.PEDESTRIAN,
    "Cyclist": AgentClass.CYCLIST,
}
PCNN_TYPES = {1: AgentClass.PEDESTRIAN, 2: AgentClass.VEHICLE, 3: AgentClass.CYCLIST}
IMAGE_WH = (1242.0, 375.0)  # KITTI image 2 (about: the sequences differ by a few pixels)


@dataclass(frozen=True, slots=True)
class GtFrame:
    """Ground truth of one frame (G boxes of the evaluated kinds) and its DontCare boxes.

    Attributes:
        ids: [G] track ids. cls: [G] ``AgentClass`` values. kind: [G] label type.
        box: [G, 7] x, y, z (box centre), yaw, length, width, height in ``map`` (m, rad).
        truncation: [G] 0, 1, 2. occlusion: [G] 0 .. 3. height_px: [G] 2D box height.
        dontcare: [D, 4] x1, y1, x2, y2 of the DontCare regions (px).
    """

    ids: np.ndarray
    cls: np.ndarray
    kind: tuple[str, ...]
    box: np.ndarray
    truncation: np.ndarray
    occlusion: np.ndarray
    height_px: np.ndarray
    dontcare: np.ndarray


@dataclass(frozen=True, slots=True)
class D2Sequence:
    """One sequence of Protocol D2: poses, ground truth, detections, camera."""

    name: str
    seq: tk.KittiSequence  # stamps and ego poses (its own gt unused)
    gt: tuple[GtFrame, ...]
    dets: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]  # (vals [M, 7], cls, score)
    T_cam_map: np.ndarray  # [n, 4, 4] map -> camera (rect) per frame
    P2: np.ndarray  # [3, 4]

    def columns(self, k: int) -> DetectionColumns:
        """The detections of frame ``k`` as the pipeline hands them to the tracker."""
        vals, cls, score = self.dets[k]
        m = len(cls)
        return DetectionColumns(
            t_ns=self.seq.t_ns[k],
            frame_ids=["base_link"] * m,
            vals=vals.copy(),
            classes=[AgentClass(c) for c in cls.tolist()],
            keypoints=[None] * m,
            track_ids=[None] * m,
            scores=score,
        )


def _cam_boxes(
    rows: np.ndarray, T_map_imu: np.ndarray, T_imu_cam: np.ndarray, yaw_ego: float
) -> tuple[np.ndarray, np.ndarray]:
    """([N, 7] boxes in map, [N, 7] in base_link) of [N, 7] label rows h w l x y z ry."""
    h, w, l = rows[:, 0], rows[:, 1], rows[:, 2]
    loc = np.column_stack([rows[:, 3], rows[:, 4] - 0.5 * h, rows[:, 5], np.ones(len(rows))])
    p_map = loc @ (T_map_imu @ T_imu_cam).T  # camera (rect) -> IMU -> map
    ry = rows[:, 6]
    d_cam = np.column_stack([np.cos(ry), np.zeros(len(ry)), -np.sin(ry)])
    d_map = d_cam @ (T_map_imu[:3, :3] @ T_imu_cam[:3, :3]).T
    yaw_map = np.arctan2(d_map[:, 1], d_map[:, 0])
    rel = p_map[:, :3] - T_map_imu[:3, 3]
    c, s = math.cos(yaw_ego), math.sin(yaw_ego)
    # map -> base_link: rotate by -yaw_ego about z
    base = np.column_stack(
        [
            c * rel[:, 0] + s * rel[:, 1],
            -s * rel[:, 0] + c * rel[:, 1],
            rel[:, 2],
            yaw_map - yaw_ego,
            l,
            w,
            h,
        ]
    )
    box = np.column_stack([p_map[:, :3], yaw_map, l, w, h])
    return box, base


def _p2(path: Path) -> np.ndarray:
    for row in tk._read_rows(path):
        if row[0].rstrip(":") == "P2":
            return np.array([float(v) for v in row[1:13]]).reshape(3, 4)
    raise tk.KittiError(f"{path}: no P2")


def load_d2(data_dir: Path, name: str) -> D2Sequence:
    """Read the labels (with the devkit's fields), the PointRCNN boxes, oxts and calib."""
    seq = tk.load_sequence(data_dir, name)
    calib = tk.read_calib(data_dir / "calib" / f"{name}.txt")
    T_imu_cam = (
        np.linalg.inv(calib["Tr_imu_velo"])
        @ np.linalg.inv(calib["Tr_velo_cam"])
        @ np.linalg.inv(calib["R_rect"])
    )
    oxts = np.array(
        [[float(v) for v in r[:6]] for r in tk._read_rows(data_dir / "oxts" / f"{name}.txt")]
    )
    T = tk.oxts_poses(oxts)
    n = len(T)
    gt_rows: list[list[list[str]]] = [[] for _ in range(n)]
    for r in tk._read_rows(data_dir / "label_02" / f"{name}.txt"):
        gt_rows[int(r[0])].append(r)
    det_rows: list[list[list[float]]] = [[] for _ in range(n)]
    for cls_dir in ("Car", "Pedestrian", "Cyclist"):
        path = data_dir / "pointrcnn" / cls_dir / f"{name}.txt"
        for line in path.read_text().splitlines():
            if line.strip():
                v = [float(x) for x in line.split(",")]
                det_rows[int(v[0])].append(v)
    gts, dets = [], []
    for k in range(n):
        gts.append(_gt_frame(gt_rows[k], T[k], T_imu_cam, float(oxts[k, 5])))
        d = np.array(det_rows[k]).reshape(-1, 15)
        _, base = _cam_boxes(d[:, 7:14], T[k], T_imu_cam, float(oxts[k, 5]))
        cls = np.array([int(PCNN_TYPES[int(t)]) for t in d[:, 1]], dtype=np.int64)
        dets.append((base, cls, 1.0 / (1.0 + np.exp(-d[:, 6]))))
    T_cam_map = np.linalg.inv(T @ T_imu_cam)
    return D2Sequence(
        name, seq, tuple(gts), tuple(dets), T_cam_map, _p2(data_dir / "calib" / f"{name}.txt")
    )


def _gt_frame(
    rows: list[list[str]], T: np.ndarray, T_imu_cam: np.ndarray, yaw_ego: float
) -> GtFrame:
    keep = [r for r in rows if r[2] in GT_KINDS]
    dc = [[float(v) for v in r[6:10]] for r in rows if r[2] == "DontCare"]
    num = np.array([[float(v) for v in r[3:17]] for r in keep]).reshape(-1, 14)
    box, _ = _cam_boxes(num[:, 7:14], T, T_imu_cam, yaw_ego)
    return GtFrame(
        ids=np.array([int(r[1]) for r in keep], dtype=np.int64),
        cls=np.array([int(GT_KINDS[r[2]]) for r in keep], dtype=np.int64),
        kind=tuple(r[2] for r in keep),
        box=box,
        truncation=num[:, 0],
        occlusion=num[:, 1],
        height_px=num[:, 6] - num[:, 4],
        dontcare=np.array(dc).reshape(-1, 4),
    )


# ------------------------------------------------------------------ geometry
def corners_bev(box: np.ndarray) -> np.ndarray:
    """[N, 4, 2] ground-plane corners (counter-clockwise) of [N, 7] map boxes."""
    c, s = np.cos(box[:, 3]), np.sin(box[:, 3])
    hl, hw = 0.5 * box[:, 4], 0.5 * box[:, 5]
    u = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)  # (along, across)
    dx = u[None, :, 0] * hl[:, None]
    dy = u[None, :, 1] * hw[:, None]
    return np.stack(
        [
            box[:, None, 0] + c[:, None] * dx - s[:, None] * dy,
            box[:, None, 1] + s[:, None] * dx + c[:, None] * dy,
        ],
        axis=-1,
    )


def _clip_area(a: np.ndarray, b: np.ndarray) -> float:
    """Area of the intersection of convex counter-clockwise polygons ``a`` and ``b``."""
    poly = list(map(tuple, a))
    for i in range(len(b)):
        if not poly:
            return 0.0
        (x1, y1), (x2, y2) = b[i], b[(i + 1) % len(b)]
        out = []
        for j in range(len(poly)):
            p, q = poly[j], poly[(j + 1) % len(poly)]
            sp = (x2 - x1) * (p[1] - y1) - (y2 - y1) * (p[0] - x1)
            sq = (x2 - x1) * (q[1] - y1) - (y2 - y1) * (q[0] - x1)
            if sp >= 0:
                out.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        poly = out
    if len(poly) < 3:
        return 0.0
    x, y = np.array(poly).T
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def iou3d(ga: np.ndarray, hb: np.ndarray) -> np.ndarray:
    """[G, H] 3D IoU of [G, 7] and [H, 7] map boxes (rotated ground-plane overlap times
    the overlap of the vertical extents, over the union of the volumes)."""
    out = np.zeros((len(ga), len(hb)))
    if not len(ga) or not len(hb):
        return out
    ca, cb = corners_bev(ga), corners_bev(hb)
    ra, rb = 0.5 * np.hypot(ga[:, 4], ga[:, 5]), 0.5 * np.hypot(hb[:, 4], hb[:, 5])
    d = np.hypot(ga[:, None, 0] - hb[None, :, 0], ga[:, None, 1] - hb[None, :, 1])
    zo = np.minimum(ga[:, None, 2] + 0.5 * ga[:, None, 6], hb[None, :, 2] + 0.5 * hb[None, :, 6])
    zo -= np.maximum(ga[:, None, 2] - 0.5 * ga[:, None, 6], hb[None, :, 2] - 0.5 * hb[None, :, 6])
    va, vb = ga[:, 4] * ga[:, 5] * ga[:, 6], hb[:, 4] * hb[:, 5] * hb[:, 6]
    for i, j in zip(*np.nonzero((d < ra[:, None] + rb[None, :]) & (zo > 0.0)), strict=True):
        inter = _clip_area(ca[i], cb[j]) * zo[i, j]
        out[i, j] = inter / (va[i] + vb[j] - inter)
    return out


def image_boxes(box: np.ndarray, T_cam_map: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """[N, 4] x1, y1, x2, y2 in image 2 of [N, 7] map boxes (clipped to the image; NaN
    for a box with a corner behind the camera)."""
    n = len(box)
    c2 = corners_bev(box)  # [N, 4, 2]
    z0, z1 = box[:, 2] - 0.5 * box[:, 6], box[:, 2] + 0.5 * box[:, 6]
    pts = np.concatenate([np.dstack([c2, np.repeat(z[:, None], 4, 1)]) for z in (z0, z1)], 1)
    hom = np.concatenate([pts, np.ones((n, 8, 1))], axis=2)  # [N, 8, 4]
    cam = hom @ T_cam_map.T  # map -> camera (rect)
    uvw = cam @ P2.T  # [N, 8, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = uvw[..., 0] / uvw[..., 2], uvw[..., 1] / uvw[..., 2]
    out = np.column_stack([u.min(1), v.min(1), u.max(1), v.max(1)])
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0.0, IMAGE_WH[0])
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0.0, IMAGE_WH[1])
    out[(cam[..., 2] < 0.1).any(axis=1)] = np.nan
    return out


def overlap_of_first(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[A, B] area of the intersection of 2D boxes over the area of ``a``'s (devkit ``'a'``)."""
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    area = ((a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]))[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((iw > 0) & (ih > 0), iw * ih / area, 0.0)
