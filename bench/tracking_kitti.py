"""Protocol D tracking benchmark on KITTI tracking (MOTA, IDF1, ID switches, RMSE, speed).

Usage: ``python bench/tracking_kitti.py --data DIR [--seqs 0000 ...] [--seed S] [--json]``
with ``DIR/label_02``, ``DIR/oxts`` and ``DIR/calib`` (default ``../shared/data/kitti_tracking``).

Ground truth (DontCare dropped) is moved into a world frame with the oxts
poses; detections are the truth corrupted by the seeded Protocol D noise
model and fed to the tracker in ``base_link`` with the ego poses. Scores
come from py-motmetrics with a 2 m match threshold on the ground plane,
per frame, on the confirmed tracks updated within one frame period (online
output: no look-ahead). RMSE is over the matched pairs, of the
RTS-smoothed and of the filtered positions. Speed counts only the
tracker's ``add_ego_pose``/``update`` calls, by wall clock and by process
CPU time, plus a synthetic 20-agents-per-frame run (``--speed-frames``).
Extras (not Protocol D): ``--stride 5`` runs at 2 Hz, ``--ctrv`` uses the
CTRV unscented filter for vehicles and cyclists.

Frames (KITTI devkit conventions):

* label location: bottom centre of the box in the rectified camera frame
  (x right, y down, z forward); ``rotation_y`` about the camera's y axis.
* camera (rect) -> velodyne: ``inv(Tr_velo_cam) @ inv(R_rect)``;
  velodyne -> IMU: ``inv(Tr_imu_velo)``.
* IMU -> map: the oxts pose, Mercator position (scale from the first
  frame's latitude) minus the first position, rotation ``Rz(yaw) Ry(pitch)
  Rx(roll)``.
* ``base_link``: at the IMU origin, rotated by the oxts yaw only (gravity
  aligned), so that a planar ``base_link -> map`` move with the ego pose
  gives the same ground-plane position as the full 3D pose.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import motmetrics as mm
import numpy as np

from tracking.config import TrackerConfig
from tracking.smoother import smooth_track
from tracking.tracker import MultiObjectTracker
from tracking.types import KITTI_TO_CLASS, AgentClass, Detection, DetectionFrame, EgoPose, Track

DEFAULT_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "kitti_tracking"
MATCH_M = 2.0  # motmetrics match threshold on the ground plane
REPORT_COAST_S = 0.1  # a confirmed track is reported while coasting this long (one 10 Hz frame)


def bench_config(ctrv: bool = False) -> TrackerConfig:
    """The tracker configuration the benchmark reports: the defaults, or CTRV
    (unscented) filters for vehicles and cyclists with ``ctrv``."""
    if ctrv:
        return TrackerConfig(ctrv_classes=(AgentClass.VEHICLE, AgentClass.CYCLIST))
    return TrackerConfig()


FRAME_NS = 100_000_000  # 10 Hz
EARTH_RADIUS_M = 6378137.0


class KittiError(Exception):
    """A KITTI file is missing or malformed."""


@dataclass(frozen=True, slots=True)
class GtObject:
    """One ground-truth box at one frame (ids are unique within a sequence)."""

    track_id: int
    agent_class: AgentClass
    xy_map: tuple[float, float]
    xy_base: tuple[float, float]
    z_base_m: float
    yaw_base_rad: float
    size_m: tuple[float, float, float]  # length, width, height


@dataclass(frozen=True, slots=True)
class KittiSequence:
    """A sequence: per-frame stamps, ego poses and ground truth."""

    name: str
    t_ns: tuple[int, ...]
    poses: tuple[EgoPose, ...]
    gt: tuple[tuple[GtObject, ...], ...]

    @property
    def n_frames(self) -> int:
        return len(self.t_ns)


def _read_rows(path: Path) -> list[list[str]]:
    try:
        return [line.split() for line in path.read_text().splitlines() if line.strip()]
    except OSError as err:
        raise KittiError(f"could not read {path}: {err}") from None


def read_calib(path: Path) -> dict[str, np.ndarray]:
    """``R_rect`` (4x4), ``Tr_velo_cam`` and ``Tr_imu_velo`` (4x4) of a sequence."""
    out = {}
    for row in _read_rows(path):
        key = row[0].rstrip(":")
        vals = np.array([float(v) for v in row[1:]])
        m = np.eye(4)
        if key == "R_rect":
            m[:3, :3] = vals.reshape(3, 3)
        elif key in ("Tr_velo_cam", "Tr_imu_velo"):
            m[:3, :4] = vals.reshape(3, 4)
        else:
            continue
        out[key] = m
    missing = {"R_rect", "Tr_velo_cam", "Tr_imu_velo"} - set(out)
    if missing:
        raise KittiError(f"{path}: missing {sorted(missing)}")
    return out


def oxts_poses(oxts: np.ndarray) -> np.ndarray:
    """[n, 4, 4] IMU -> map poses from oxts rows (devkit Mercator, first position at 0)."""
    lat, lon, alt = oxts[:, 0], oxts[:, 1], oxts[:, 2]
    roll, pitch, yaw = oxts[:, 3], oxts[:, 4], oxts[:, 5]
    scale = math.cos(lat[0] * math.pi / 180.0)
    tx = scale * lon * math.pi * EARTH_RADIUS_M / 180.0
    ty = scale * EARTH_RADIUS_M * np.log(np.tan((90.0 + lat) * math.pi / 360.0))
    n = len(oxts)
    T = np.zeros((n, 4, 4))
    for i in range(n):
        cr, sr = math.cos(roll[i]), math.sin(roll[i])
        cp, sp = math.cos(pitch[i]), math.sin(pitch[i])
        cy, sy = math.cos(yaw[i]), math.sin(yaw[i])
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        T[i, :3, :3] = Rz @ Ry @ Rx
        T[i, :3, 3] = (tx[i] - tx[0], ty[i] - ty[0], alt[i] - alt[0])
        T[i, 3, 3] = 1.0
    return T


def load_sequence(data_dir: Path, seq: str) -> KittiSequence:
    """Read ``label_02``, ``oxts`` and ``calib`` of one sequence (DontCare dropped)."""
    calib = read_calib(data_dir / "calib" / f"{seq}.txt")
    oxts = np.array(
        [[float(v) for v in r[:6]] for r in _read_rows(data_dir / "oxts" / f"{seq}.txt")]
    )
    T_map_imu = oxts_poses(oxts)
    # camera (rect) -> IMU
    T_imu_cam = (
        np.linalg.inv(calib["Tr_imu_velo"])
        @ np.linalg.inv(calib["Tr_velo_cam"])
        @ np.linalg.inv(calib["R_rect"])
    )
    n = len(oxts)
    per_frame: list[list[GtObject]] = [[] for _ in range(n)]
    for r in _read_rows(data_dir / "label_02" / f"{seq}.txt"):
        frame, tid, kind = int(r[0]), int(r[1]), r[2]
        if kind == "DontCare":
            continue
        if frame >= n:
            raise KittiError(f"{data_dir}/label_02/{seq}.txt: frame {frame} has no oxts row")
        h, w, l = float(r[10]), float(r[11]), float(r[12])
        loc = np.array([float(r[13]), float(r[14]) - 0.5 * h, float(r[15]), 1.0])  # box centre
        ry = float(r[16])
        T = T_map_imu[frame]
        yaw_ego = float(oxts[frame, 5])
        c, s = math.cos(yaw_ego), math.sin(yaw_ego)
        p_imu = T_imu_cam @ loc
        p_map = T @ p_imu
        d_map = T[:3, :3] @ (T_imu_cam[:3, :3] @ np.array([math.cos(ry), 0.0, -math.sin(ry)]))
        rel = p_map[:3] - T[:3, 3]
        # map -> base_link: rotate by -yaw_ego about z
        xb, yb = c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]
        yaw_map = math.atan2(d_map[1], d_map[0])
        per_frame[frame].append(
            GtObject(
                track_id=tid,
                agent_class=KITTI_TO_CLASS.get(kind, AgentClass.UNKNOWN),
                xy_map=(float(p_map[0]), float(p_map[1])),
                xy_base=(xb, yb),
                z_base_m=float(rel[2]),
                yaw_base_rad=yaw_map - yaw_ego,
                size_m=(l, w, h),
            )
        )
    t_ns = tuple(i * FRAME_NS for i in range(n))
    poses = tuple(
        EgoPose(
            t_ns=t_ns[i],
            x_m=float(T_map_imu[i, 0, 3]),
            y_m=float(T_map_imu[i, 1, 3]),
            z_m=float(T_map_imu[i, 2, 3]),
            yaw_rad=float(oxts[i, 5]),
        )
        for i in range(n)
    )
    return KittiSequence(seq, t_ns, poses, tuple(tuple(f) for f in per_frame))


@dataclass(frozen=True, slots=True)
class NoiseModel:
    """Protocol D: position and heading noise, drops, false positives near the ego."""

    pos_std_m: float = 0.3
    yaw_std_rad: float = 0.1
    drop_prob: float = 0.10
    fp_rate: float = 0.05  # false positives per frame: Poisson, mean fp_rate x objects in the frame
    fp_radius_m: float = 40.0


_FP_BOXES = (
    (AgentClass.VEHICLE, (4.2, 1.8, 1.6)),
    (AgentClass.PEDESTRIAN, (0.8, 0.6, 1.7)),
    (AgentClass.CYCLIST, (1.8, 0.6, 1.7)),
)


def noisy_frames(
    seq: KittiSequence, seed: int, noise: NoiseModel | None = None
) -> list[DetectionFrame]:
    """Detections in ``base_link``: the ground truth corrupted by the seeded noise model.

    The generator is seeded by ``(seed, sequence number)``, so a sequence gets
    the same noise whichever other sequences are run with it.
    """
    nm = noise or NoiseModel()
    rng = np.random.default_rng([seed, int(seq.name) if seq.name.isdigit() else 0])
    frames = []
    for t, objs in zip(seq.t_ns, seq.gt, strict=True):
        dets = []
        for o in objs:
            if rng.random() < nm.drop_prob:
                continue
            ex, ey = rng.normal(0.0, nm.pos_std_m, 2)
            dets.append(
                Detection(
                    t_ns=t,
                    frame_id="base_link",
                    x_m=o.xy_base[0] + ex,
                    y_m=o.xy_base[1] + ey,
                    z_m=o.z_base_m,
                    length_m=o.size_m[0],
                    width_m=o.size_m[1],
                    height_m=o.size_m[2],
                    yaw_rad=o.yaw_base_rad + rng.normal(0.0, nm.yaw_std_rad),
                    agent_class=o.agent_class,
                )
            )
        for _ in range(rng.poisson(nm.fp_rate * len(objs))):
            r, a = nm.fp_radius_m * math.sqrt(rng.random()), rng.uniform(-math.pi, math.pi)
            cls, (l, w, h) = _FP_BOXES[rng.integers(len(_FP_BOXES))]
            dets.append(
                Detection(
                    t_ns=t,
                    frame_id="base_link",
                    x_m=r * math.cos(a),
                    y_m=r * math.sin(a),
                    z_m=-1.0,
                    length_m=l,
                    width_m=w,
                    height_m=h,
                    yaw_rad=rng.uniform(-math.pi, math.pi),
                    agent_class=cls,
                    score=0.5,
                )
            )
        rng.shuffle(dets)
        frames.append(DetectionFrame(t_ns=t, frame_id="base_link", detections=tuple(dets)))
    return frames


# ---------------------------------------------------------------------- scoring
@dataclass(frozen=True, slots=True)
class SequenceResult:
    """Protocol D figures of one sequence (or the total)."""

    name: str
    frames: int
    gt_boxes: int
    mota: float
    idf1: float
    id_switches: int
    rmse_smoothed_m: float
    rmse_filtered_m: float
    tracker_s: float
    tracker_cpu_s: float
    detections: int
    stats: dict[str, int]

    @property
    def frames_per_cpu_s(self) -> float:
        return self.frames / self.tracker_cpu_s if self.tracker_cpu_s > 0 else float("inf")

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.tracker_s if self.tracker_s > 0 else float("inf")

    @property
    def detections_per_s(self) -> float:
        return self.detections / self.tracker_s if self.tracker_s > 0 else float("inf")


@dataclass(slots=True)
class _Run:
    """What one tracker run over a sequence leaves for scoring."""

    acc: mm.MOTAccumulator
    hyp_xy: dict[tuple[int, int], tuple[float, float]]  # (frame, track id) -> filtered xy
    finished: list[Track]
    tracker_s: float
    tracker_cpu_s: float
    detections: int
    stats: dict[str, int]


def track_sequence(
    seq: KittiSequence, frames: list[DetectionFrame], config: TrackerConfig, report_coast_s: float
) -> _Run:
    """Run the tracker over ``frames``; score each frame's confirmed tracks against the truth.

    A confirmed track is reported at a frame if it was updated within
    ``report_coast_s`` (a short coast bridges a dropped detection). Only the
    ``add_ego_pose``/``update`` calls are timed.
    """
    trk = MultiObjectTracker(config)
    acc = mm.MOTAccumulator(auto_id=False)
    hyp_xy: dict[tuple[int, int], tuple[float, float]] = {}
    last_seen: dict[int, int] = {}
    coast_ns = round(report_coast_s * 1e9)
    n_poses = len(seq.poses)
    t0, c0 = time.perf_counter(), time.process_time()
    trk.add_ego_pose(seq.poses[0])
    tracker_s, tracker_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    for k, frame in enumerate(frames):
        t0, c0 = time.perf_counter(), time.process_time()
        if k + 1 < n_poses:  # poses arrive a little ahead of the detections
            trk.add_ego_pose(seq.poses[k + 1])
        trk.update(frame)
        tracker_s += time.perf_counter() - t0
        tracker_cpu_s += time.process_time() - c0
        hyps = []
        for tid, state in trk.latest_states():
            if state.updated:
                last_seen[tid] = frame.t_ns
            if frame.t_ns - last_seen.get(tid, frame.t_ns) <= coast_ns:
                hyps.append((tid, state.x_m, state.y_m))
                hyp_xy[(k, tid)] = (state.x_m, state.y_m)
        gt = seq.gt[k]
        gt_xy = np.array([o.xy_map for o in gt]).reshape(len(gt), 2)
        h_xy = np.array([h[1:] for h in hyps]).reshape(len(hyps), 2)
        d2 = mm.distances.norm2squared_matrix(gt_xy, h_xy, max_d2=MATCH_M**2)
        acc.update([o.track_id for o in gt], [h[0] for h in hyps], d2, frameid=k)
    finished = trk.finish()
    return _Run(
        acc, hyp_xy, finished, tracker_s, tracker_cpu_s, trk.stats.detections, trk.stats.as_dict()
    )


def _rmse(run: _Run, seq: KittiSequence, config: TrackerConfig) -> tuple[float, float]:
    """Position RMSE (m) of smoothed and of filtered states over the matched pairs."""
    k_of = {t: k for k, t in enumerate(seq.t_ns)}
    smoothed: dict[tuple[int, int], tuple[float, float]] = {}
    for tr in run.finished:
        sm = smooth_track(tr, config)
        for st in sm.states:
            smoothed[(k_of[st.t_ns], tr.track_id)] = (st.x_m, st.y_m)
    gt_xy = {(k, o.track_id): o.xy_map for k, objs in enumerate(seq.gt) for o in objs}
    ev = run.acc.mot_events
    pairs = ev[ev["Type"].isin(["MATCH", "SWITCH"])]
    e_s, e_f = [], []
    for (frame, _), row in pairs.iterrows():
        key, hid = (int(frame), int(row["OId"])), int(row["HId"])
        g = gt_xy[key]
        f = run.hyp_xy[(key[0], hid)]
        e_f.append((f[0] - g[0]) ** 2 + (f[1] - g[1]) ** 2)
        s = smoothed.get((key[0], hid), f)  # a reported coast trimmed from the track: filtered
        e_s.append((s[0] - g[0]) ** 2 + (s[1] - g[1]) ** 2)
    if not e_s:
        return float("nan"), float("nan")
    return math.sqrt(float(np.mean(e_s))), math.sqrt(float(np.mean(e_f)))


def subsample(seq: KittiSequence, stride: int) -> KittiSequence:
    """Every ``stride``-th frame (stride 5 turns the 10 Hz log into a 2 Hz one)."""
    return KittiSequence(seq.name, seq.t_ns[::stride], seq.poses[::stride], seq.gt[::stride])


def evaluate(
    data_dir: Path,
    seqs: list[str],
    seed: int = 0,
    config: TrackerConfig | None = None,
    report_coast_s: float = REPORT_COAST_S,
    stride: int = 1,
) -> list[SequenceResult]:
    """Protocol D over ``seqs``: one result per sequence and a last one, ``total``.

    ``stride`` > 1 keeps every stride-th frame (an extra, not Protocol D);
    ``report_coast_s`` is then scaled by it (one frame period).
    """
    cfg = config or bench_config()
    report_coast_s *= stride
    runs, results = [], []
    for name in seqs:
        seq = subsample(load_sequence(data_dir, name), stride)
        run = track_sequence(seq, noisy_frames(seq, seed), cfg, report_coast_s)
        runs.append(run)
        rmse_s, rmse_f = _rmse(run, seq, cfg)
        results.append((name, seq.n_frames, run, rmse_s, rmse_f))
    mh = mm.metrics.create()
    summary = mh.compute_many(
        [r.acc for r in runs],
        names=seqs,
        metrics=["mota", "idf1", "num_switches", "num_objects"],
        generate_overall=True,
    )
    out = []
    for name, n_frames, run, rmse_s, rmse_f in results:
        row = summary.loc[name]
        out.append(
            SequenceResult(
                name,
                n_frames,
                int(row["num_objects"]),
                float(row["mota"]),
                float(row["idf1"]),
                int(row["num_switches"]),
                rmse_s,
                rmse_f,
                run.tracker_s,
                run.tracker_cpu_s,
                run.detections,
                run.stats,
            )
        )
    row = summary.loc["OVERALL"]
    sq_s = sum(r.rmse_smoothed_m**2 * _n_matched(rr) for r, rr in zip(out, runs, strict=True))
    sq_f = sum(r.rmse_filtered_m**2 * _n_matched(rr) for r, rr in zip(out, runs, strict=True))
    n_m = sum(_n_matched(rr) for rr in runs)
    stats: dict[str, int] = {}
    for r in out:
        for k, v in r.stats.items():
            stats[k] = stats.get(k, 0) + v
    out.append(
        SequenceResult(
            "total",
            sum(r.frames for r in out),
            int(row["num_objects"]),
            float(row["mota"]),
            float(row["idf1"]),
            int(row["num_switches"]),
            math.sqrt(sq_s / max(n_m, 1)),
            math.sqrt(sq_f / max(n_m, 1)),
            sum(r.tracker_s for r in out),
            sum(r.tracker_cpu_s for r in out),
            sum(r.detections for r in out),
            stats,
        )
    )
    return out


def _n_matched(run: _Run) -> int:
    ev = run.acc.mot_events
    return int(ev["Type"].isin(["MATCH", "SWITCH"]).sum())


# ------------------------------------------------------------------------ speed
@dataclass(frozen=True, slots=True)
class SpeedResult:
    """Tracker-alone speed: best of the repeats, by wall clock and by process CPU time."""

    agents: int
    frames: int
    frames_per_s: float
    frames_per_cpu_s: float

    @property
    def detections_per_s(self) -> float:
        return self.frames_per_s * self.agents


def synthetic_scene(
    n_agents: int, n_frames: int, seed: int = 0
) -> tuple[list[EgoPose], list[DetectionFrame]]:
    """The speed check's scene: ``n_agents`` agents (mixed classes) at constant velocity near
    a moving ego, all of them in every frame (σ 0.3 m), in ``base_link``; a pose per frame."""
    rng = np.random.default_rng(seed)
    classes = [AgentClass.VEHICLE, AgentClass.PEDESTRIAN, AgentClass.CYCLIST]
    cls = [classes[i % 3] for i in range(n_agents)]
    xy0 = rng.uniform(-40.0, 40.0, (n_agents, 2))
    v = rng.normal(0.0, 2.0, (n_agents, 2))
    frames, poses = [], []
    for k in range(n_frames):
        t = k * FRAME_NS
        ego = np.array([10.0 * k * 0.1, 0.0])
        poses.append(EgoPose(t_ns=t, x_m=float(ego[0]), y_m=0.0, z_m=0.0, yaw_rad=0.0))
        xy = ego + xy0 + v * (k * 0.1) + rng.normal(0.0, 0.3, (n_agents, 2)) - ego
        dets = tuple(
            Detection(
                t_ns=t,
                frame_id="base_link",
                x_m=float(xy[i, 0]),
                y_m=float(xy[i, 1]),
                z_m=0.0,
                length_m=4.0,
                width_m=1.8,
                height_m=1.5,
                yaw_rad=0.0,
                agent_class=cls[i],
            )
            for i in range(n_agents)
        )
        frames.append(DetectionFrame(t_ns=t, frame_id="base_link", detections=dets))
    return poses, frames


def synthetic_speed(
    n_agents: int = 20,
    n_frames: int = 2000,
    seed: int = 0,
    config: TrackerConfig | None = None,
    repeats: int = 3,
) -> SpeedResult:
    """Speed of the tracker alone (``add_ego_pose`` + ``update``) on :func:`synthetic_scene`.

    The best of ``repeats`` runs is kept (the machine may be shared); CPU time of the
    process is reported beside wall time.
    """
    poses, frames = synthetic_scene(n_agents, n_frames, seed)
    best_wall, best_cpu = math.inf, math.inf
    for _ in range(repeats):
        trk = MultiObjectTracker(config or bench_config())
        w0, c0 = time.perf_counter(), time.process_time()
        for pose, frame in zip(poses, frames, strict=True):
            trk.add_ego_pose(pose)
            trk.update(frame)
        best_wall = min(best_wall, time.perf_counter() - w0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return SpeedResult(n_agents, n_frames, n_frames / best_wall, n_frames / best_cpu)


# ------------------------------------------------------------------------- main
def _table(results: list[SequenceResult]) -> str:
    head = (
        f"{'seq':>6} {'frames':>6} {'gt':>6} {'MOTA':>7} {'IDF1':>7} {'IDsw':>5} "
        f"{'RMSEsm':>7} {'RMSEf':>7} {'frames/s':>9} {'dets/s':>9} {'fr/CPUs':>9}"
    )
    lines = [head]
    for r in results:
        lines.append(
            f"{r.name:>6} {r.frames:>6} {r.gt_boxes:>6} {r.mota:>7.4f} {r.idf1:>7.4f} "
            f"{r.id_switches:>5} {r.rmse_smoothed_m:>7.3f} {r.rmse_filtered_m:>7.3f} "
            f"{r.frames_per_s:>9.0f} {r.detections_per_s:>9.0f} {r.frames_per_cpu_s:>9.0f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run Protocol D on KITTI tracking and the synthetic 20-agent speed check."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="KITTI tracking dir")
    p.add_argument("--seqs", nargs="*", default=None, help="sequence names (default: all)")
    p.add_argument(
        "--seed", type=int, default=0, help="noise seed (mixed with the sequence number)"
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--stride", type=int, default=1, help="keep every n-th frame (5: 2 Hz; extra)")
    p.add_argument("--ctrv", action="store_true", help="CTRV (UKF) for vehicles and cyclists")
    p.add_argument(
        "--speed-frames", type=int, default=2000, help="frames of the speed check (0: skip)"
    )
    p.add_argument(
        "--detections",
        choices=("noise", "pointrcnn"),
        default="noise",
        help="noise: Protocol D; pointrcnn: Protocol D2 (bench/tracking_d2.py)",
    )
    ns, rest = p.parse_known_args(argv)
    if ns.detections == "pointrcnn":
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import tracking_d2

        return int(tracking_d2.main(list(sys.argv[1:] if argv is None else argv)))
    if rest:
        p.error(f"unrecognized arguments: {' '.join(rest)}")
    seqs = ns.seqs or sorted(f.stem for f in (ns.data / "label_02").glob("*.txt"))
    if not seqs:
        print(f"no sequences under {ns.data / 'label_02'}", file=sys.stderr)
        return 2
    try:
        cfg = bench_config(ctrv=ns.ctrv)
        results = evaluate(ns.data, seqs, seed=ns.seed, config=cfg, stride=ns.stride)
    except KittiError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    speed = (
        synthetic_speed(n_frames=ns.speed_frames, seed=ns.seed, config=cfg)
        if ns.speed_frames
        else None
    )
    if ns.json:
        doc = {
            "protocol": "D",
            "seed": ns.seed,
            "stride": ns.stride,
            "ctrv": ns.ctrv,
            "sequences": [
                {
                    **{k: getattr(r, k) for k in SequenceResult.__slots__},
                    "frames_per_s": r.frames_per_s,
                    "frames_per_cpu_s": r.frames_per_cpu_s,
                    "detections_per_s": r.detections_per_s,
                }
                for r in results
            ],
            "synthetic_speed": None
            if speed is None
            else {
                "agents": speed.agents,
                "frames": speed.frames,
                "frames_per_s": speed.frames_per_s,
                "frames_per_cpu_s": speed.frames_per_cpu_s,
                "detections_per_s": speed.detections_per_s,
            },
        }
        print(json.dumps(doc, indent=2))
    else:
        print(
            f"Protocol D, KITTI tracking, seed {ns.seed}, match {MATCH_M} m, "
            f"report coast {REPORT_COAST_S * ns.stride:g} s, stride {ns.stride}, "
            f"vehicle/cyclist model {'CTRV' if ns.ctrv else 'CV'}"
        )
        print(_table(results))
        if speed is not None:
            print(
                f"synthetic {speed.agents} agents/frame, {speed.frames} frames, best of 3: "
                f"{speed.frames_per_s:.0f} frames/s wall "
                f"({speed.detections_per_s:.0f} detections/s), "
                f"{speed.frames_per_cpu_s:.0f} frames per CPU second"
            )
        print("input stats (total):", {k: v for k, v in results[-1].stats.items() if v})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
