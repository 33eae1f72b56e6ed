"""Protocol D2: tracking real detector output (KITTI tracking + PointRCNN boxes).

Usage: ``python bench/tracking_kitti.py --detections pointrcnn [--split val|train] [--json]``
(or this module); ``--tune`` re-runs the choice of the birth scores on the train split.

The detections of each frame go to the tracker as the pipeline hands them over
(:class:`tracking.ingest.DetectionColumns` in ``base_link``, scores in [0, 1], ego poses
a frame ahead) with the tracker configuration ``replay run`` builds; its output
at each frame is what ``replay run`` predicts from: the histories of the confirmed tracks
valid at that frame (``MultiObjectTracker.histories``, newest updated state at most
``history_max_age_s`` old, moved to the frame time).

Scored per class (Car = Car + Van, Pedestrian, Cyclist) and in total with py-motmetrics
at two criteria: 2 m on the ground plane and 3D IoU >= 0.25; each plain (every labelled
box of the class counts) and with the KITTI devkit's ignore rules (``devkit``, as
AB3DMOT's script, :func:`_devkit_filter`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import kitti_d2 as kd
import motmetrics as mm
import numpy as np
import tracking_kitti as tk
from scipy.optimize import linear_sum_assignment

from tracking.config import TrackerConfig
from tracking.tracker import MultiObjectTracker
from tracking.types import AgentClass

VAL = ("0001", "0006", "0008", "0010", "0012", "0013", "0014", "0015")
TRAIN = ("0000", "0002", "0003", "0004", "0005", "0007", "0009", "0011")
CRITERIA = ("2m", "iou")
VARIANTS = ("plain", "devkit")
MATCH_M, MIN_IOU = 2.0, 0.25
# the devkit's rules (AB3DMOT's evaluate script): these ground-truth boxes are ignored
MAX_TRUNCATION, MAX_OCCLUSION, MIN_HEIGHT_PX = 0, 2, 25.0
NEIGHBOUR_KINDS = {"Van", "Person"}  # neighbouring classes of Car and Pedestrian: ignored
DONTCARE_OVERLAP = 0.5  # a left-over output box this much inside a DontCare region: ignored
# AB3DMOT on this split (published, 3D IoU 0.25, devkit rules, val thresholds, 11 val seqs)
AB3DMOT_MOTA = {"Car": 0.8647, "Pedestrian": 0.7386, "Cyclist": 0.8479}
AB3DMOT_FPS = 108.7
# birth scores chosen on train by --tune (raw PointRCNN confidence 3, 4, 4 as probabilities)
D2_BIRTH = {
    AgentClass.VEHICLE: 0.9526,
    AgentClass.PEDESTRIAN: 0.982,
    AgentClass.CYCLIST: 0.982,
    AgentClass.UNKNOWN: 0.0,
}


@dataclass(slots=True)
class _Accs:
    """One motmetrics accumulator per (class, criterion, variant)."""

    accs: dict[tuple[int, str, str], mm.MOTAccumulator] = field(default_factory=dict)

    def get(self, key: tuple[int, str, str]) -> mm.MOTAccumulator:
        if key not in self.accs:
            self.accs[key] = mm.MOTAccumulator(auto_id=False)
        return self.accs[key]


@dataclass(frozen=True, slots=True)
class SeqRun:
    """A tracker run over one sequence: accumulators and timing."""

    name: str
    frames: int
    accs: dict[tuple[int, str, str], mm.MOTAccumulator]
    tracker_s: float
    tracker_cpu_s: float
    stats: dict[str, int]


def outputs(trk: MultiObjectTracker, t_ns: int) -> tuple[list[int], np.ndarray, np.ndarray]:
    """(track ids, [H] classes, [H, 7] map boxes) of what ``replay run`` predicts from at
    ``t_ns``: the confirmed tracks' histories valid now (``take_scene``)."""
    hist = [h for h in trk.histories(t_ns, 1, 0.1) if h.valid[-1]]
    z = {tid: st.z_m for tid, st in trk.latest_states()}
    box = np.array([(*h.xy_m[-1], z[h.track_id], h.yaw_rad[-1], *h.size_m) for h in hist])
    return (
        [h.track_id for h in hist],
        np.array([int(h.agent_class) for h in hist], dtype=np.int64),
        box.reshape(len(hist), 7),
    )


def _dist(criterion: str, g: np.ndarray, h: np.ndarray) -> np.ndarray:
    """[G, H] motmetrics distances (NaN: no match) of map boxes."""
    if criterion == "2m":
        d2 = (g[:, None, 0] - h[None, :, 0]) ** 2 + (g[:, None, 1] - h[None, :, 1]) ** 2
        return np.where(d2 <= MATCH_M**2, d2, np.nan)
    iou = kd.iou3d(g, h)
    return np.where(iou >= MIN_IOU, 1.0 - iou, np.nan)


def _devkit_filter(
    d: np.ndarray, ignored_gt: np.ndarray, hyp_ignorable: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(kept GT rows, kept output rows) under the devkit's rules.

    One Hungarian match over every box of the class (ignored ones too): an output box
    matched to an ignored GT box counts neither as a hit nor as a false positive; an
    ignored GT box is never a miss; an output box matched to nothing that lies in a
    DontCare region or is lower than 25 px (``hyp_ignorable``) is no false positive.
    """
    g, h = d.shape
    matched_h = np.full(h, -1)
    if g and h:
        cost = np.where(np.isnan(d), 1e6, d)
        r, c = linear_sum_assignment(cost)
        ok = ~np.isnan(d[r, c])
        matched_h[c[ok]] = r[ok]
    keep_h = np.ones(h, dtype=bool)
    if g:
        keep_h[(matched_h >= 0) & ignored_gt[np.maximum(matched_h, 0)]] = False
    keep_h[(matched_h < 0) & hyp_ignorable] = False
    return (~ignored_gt).nonzero()[0], keep_h.nonzero()[0]


def _score_frame(
    accs: _Accs,
    k: int,
    gt: kd.GtFrame,
    ids: list[int],
    cls: np.ndarray,
    box: np.ndarray,
    s: kd.D2Sequence,
    criteria: Iterable[str],
    variants: Iterable[str],
) -> None:
    """Add frame ``k`` to the accumulators of every class, criterion and variant."""
    ignorable = None
    if "devkit" in variants:
        img = kd.image_boxes(box, s.T_cam_map[k], s.P2)
        hgt = img[:, 3] - img[:, 1]
        in_dc = (kd.overlap_of_first(img, gt.dontcare) > DONTCARE_OVERLAP).any(axis=1)
        ignorable = in_dc | (hgt < MIN_HEIGHT_PX)
        neighbour = np.array([kind in NEIGHBOUR_KINDS for kind in gt.kind], dtype=bool)
        gt_ignored = (
            (gt.truncation > MAX_TRUNCATION)
            | (gt.occlusion > MAX_OCCLUSION)
            | (gt.height_px < MIN_HEIGHT_PX)
            | neighbour
        )
    for c in kd.EVAL_CLASSES:
        gi, hi = (gt.cls == int(c)).nonzero()[0], (cls == int(c)).nonzero()[0]
        for crit in criteria:
            d = _dist(crit, gt.box[gi], box[hi])
            for var in variants:
                if var == "plain":
                    plain = np.array([kind != "Person" for kind in gt.kind], dtype=bool)[gi]
                    g_rows, h_rows = plain.nonzero()[0], np.arange(len(hi))
                else:
                    assert ignorable is not None
                    g_rows, h_rows = _devkit_filter(d, gt_ignored[gi], ignorable[hi])
                accs.get((int(c), crit, var)).update(
                    gt.ids[gi][g_rows].tolist(),
                    [ids[j] for j in hi[h_rows].tolist()],
                    d[np.ix_(g_rows, h_rows)],
                    frameid=k,
                )


def run_sequence(
    s: kd.D2Sequence,
    config: TrackerConfig,
    criteria: Iterable[str] = CRITERIA,
    variants: Iterable[str] = VARIANTS,
) -> SeqRun:
    """Track one sequence and score every frame's output (only the tracker calls timed)."""
    trk = MultiObjectTracker(config)
    accs = _Accs()
    poses, n = s.seq.poses, s.seq.n_frames
    wall = cpu = 0.0
    trk.add_ego_pose(poses[0])
    for k in range(n):
        cols = s.columns(k)
        t0, c0 = time.perf_counter(), time.process_time()
        if k + 1 < n:  # poses arrive a little ahead of the detections
            trk.add_ego_pose(poses[k + 1])
        trk.update(cols)
        ids, cls, box = outputs(trk, s.seq.t_ns[k])
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        _score_frame(accs, k, s.gt[k], ids, cls, box, s, tuple(criteria), tuple(variants))
    return SeqRun(s.name, n, accs.accs, wall, cpu, trk.stats.as_dict())


METRICS = ["mota", "idf1", "num_switches", "num_false_positives", "num_misses", "num_objects"]


def summarize(runs: list[SeqRun]) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """``{variant: {criterion: {class or 'total': {mota, idf1, idsw, fp, fn, gt}}}}``."""
    mh = mm.metrics.create()
    keys = sorted({k for r in runs for k in r.accs})
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for var in sorted({k[2] for k in keys}):
        for crit in sorted({k[1] for k in keys}):
            row: dict[str, dict[str, float]] = {}
            every: list[mm.MOTAccumulator] = []
            for c in kd.EVAL_CLASSES:
                accs = [r.accs[(int(c), crit, var)] for r in runs if (int(c), crit, var) in r.accs]
                every += accs
                row[kd.CLASS_NAMES[c]] = _figures(mh, accs)
            row["total"] = _figures(mh, every)
            out.setdefault(var, {})[crit] = row
    return out


def _figures(mh: mm.metrics.MetricsHost, accs: list[mm.MOTAccumulator]) -> dict[str, float]:
    df = mh.compute_many(
        accs, metrics=METRICS, names=[str(i) for i in range(len(accs))], generate_overall=True
    )
    r = df.loc["OVERALL"]
    return {
        "mota": float(r["mota"]),
        "idf1": float(r["idf1"]),
        "idsw": int(r["num_switches"]),
        "fp": int(r["num_false_positives"]),
        "fn": int(r["num_misses"]),
        "gt": int(r["num_objects"]),
    }


Summary = dict[str, dict[str, dict[str, dict[str, float]]]]


def evaluate(
    seqs: list[kd.D2Sequence],
    config: TrackerConfig,
    criteria: Iterable[str] = CRITERIA,
    variants: Iterable[str] = VARIANTS,
) -> tuple[Summary, dict[str, float]]:
    """(:func:`summarize` of the runs, speed: frames, frames/s and frames per CPU-second)."""
    runs = [run_sequence(s, config, criteria, variants) for s in seqs]
    frames = sum(r.frames for r in runs)
    wall, cpu = sum(r.tracker_s for r in runs), sum(r.tracker_cpu_s for r in runs)
    stats: dict[str, float] = {
        "frames": frames,
        "frames_per_s": frames / wall,
        "frames_per_cpu_s": frames / cpu,
    }
    for r in runs:
        for k, v in r.stats.items():
            if k in (
                "unborn_detections",
                "below_score_detections",
                "duplicate_detections",
                "tracks_confirmed",
                "detections",
            ):
                stats[k] = stats.get(k, 0) + v
    return summarize(runs), stats


def load_split(data_dir: Path, names: Iterable[str]) -> list[kd.D2Sequence]:
    """The sequences of ``names`` (train or val) with their detections."""
    return [kd.load_d2(data_dir, n) for n in names]


def class_of(name: str) -> AgentClass:
    return {v: k for k, v in kd.CLASS_NAMES.items()}[name]


def replay_config(**changes: Any) -> TrackerConfig:
    """The tracker configuration ``replay run`` builds (its default ``--min-score``)."""
    from replay.pipeline.config import DEFAULT_MIN_SCORE

    return dataclasses.replace(TrackerConfig(min_score=DEFAULT_MIN_SCORE), **changes)


def tune_birth(
    train: list[kd.D2Sequence], raw: Iterable[float] = (2, 3, 4, 5, 6)
) -> dict[str, tuple[float, dict[float, float]]]:
    """Per class, the birth score chosen on ``train`` (3D IoU, plain): the grid value of raw
    PointRCNN confidence (an interior one) whose MOTA averaged with its two grid neighbours
    is best (the middle
    of the plateau, not a lone peak: pedestrians are few in train). The classes do not
    interact (association is class-gated), so one run per value serves all three."""
    grid = list(raw)
    mota: dict[str, dict[float, float]] = {kd.CLASS_NAMES[c]: {} for c in kd.EVAL_CLASSES}
    for r in grid:
        p = 1.0 / (1.0 + math.exp(-r))
        cfg = replay_config(birth_min_score={c: p for c in AgentClass})
        summ, _ = evaluate(train, cfg, ("iou",), ("plain",))
        for name in mota:
            mota[name][r] = summ["plain"]["iou"][name]["mota"]
    out = {}
    for name, m in mota.items():
        v = [m[r] for r in grid]
        smooth = [np.mean(v[i - 1 : i + 2]) for i in range(1, len(v) - 1)]  # interior only
        out[name] = (grid[1 + int(np.argmax(smooth))], m)
    return out


def _print_table(summ: dict[str, dict[str, dict[str, dict[str, float]]]]) -> None:
    for var, by_crit in summ.items():
        for crit, rows in by_crit.items():
            print(f"\n{var} rules, {'2 m' if crit == '2m' else '3D IoU >= 0.25'}:")
            print(
                f"{'class':>10} {'MOTA':>7} {'IDF1':>7} {'IDsw':>5} {'FP':>6} {'FN':>6} "
                f"{'GT':>6} {'AB3DMOT':>8}"
            )
            for name, r in rows.items():
                ab = AB3DMOT_MOTA.get(name) if (var, crit) == ("devkit", "iou") else None
                print(
                    f"{name:>10} {r['mota']:>7.3f} {r['idf1']:>7.3f} {r['idsw']:>5} "
                    f"{r['fp']:>6} {r['fn']:>6} {r['gt']:>6} "
                    f"{'' if ab is None else f'{ab:.3f}':>8}"
                )


def main(argv: list[str] | None = None) -> int:
    """Protocol D2 on the val (or train) sequences; ``--tune`` picks the birth scores."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=Path(tk.DEFAULT_DATA), help="KITTI tracking dir")
    p.add_argument("--split", choices=("val", "train"), default="val")
    p.add_argument("--seqs", nargs="*", default=None, help="sequence names (default: the split)")
    p.add_argument("--tune", action="store_true", help="choose the birth scores on train")
    p.add_argument(
        "--d2-birth",
        action="store_true",
        help="the birth scores chosen on train (D2_BIRTH) instead of the defaults",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ns, _ = p.parse_known_args(argv)
    names = ns.seqs or (VAL if ns.split == "val" else TRAIN)
    if not (ns.data / "pointrcnn").is_dir():
        print(f"no PointRCNN detections under {ns.data / 'pointrcnn'}", file=sys.stderr)
        return 2
    try:
        if ns.tune:
            tuned = tune_birth(load_split(ns.data, TRAIN))
            print(json.dumps({k: {"raw": v[0], "mota": v[1]} for k, v in tuned.items()}))
            return 0
        cfg = replay_config(birth_min_score=D2_BIRTH) if ns.d2_birth else replay_config()
        summ, speed = evaluate(load_split(ns.data, names), cfg)
    except (tk.KittiError, OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if ns.json:
        print(
            json.dumps(
                {
                    "protocol": "D2",
                    "sequences": list(names),
                    "speed": speed,
                    "ab3dmot": {"mota": AB3DMOT_MOTA, "fps": AB3DMOT_FPS},
                    "results": summ,
                },
                indent=2,
            )
        )
        return 0
    print(
        f"Protocol D2, KITTI + PointRCNN, {ns.split} ({' '.join(names)}), replay run's "
        f"tracker configuration and output"
    )
    _print_table(summ)
    print(
        f"\n{speed['frames']:.0f} frames: {speed['frames_per_s']:.0f} frames/s wall, "
        f"{speed['frames_per_cpu_s']:.0f} per CPU second (AB3DMOT: {AB3DMOT_FPS} FPS, Car)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
