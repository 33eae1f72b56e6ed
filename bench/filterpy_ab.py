"""Issue #20: the batched filter bank against one filterpy filter per track, side by side.

Usage: ``python bench/filterpy_ab.py [--agents 20 100] [--frames 2000] [--rounds 7]
[--seqs 0006 0012 0014] [--data DIR] [--json]``

Both backends (``TrackerConfig(filter_backend="batched"|"filterpy")``, otherwise the
Protocol D configuration of ``bench/tracking_kitti.py``) run in this one process, on the
same inputs, in interleaved rounds (the order alternates round by round), each run a
fresh tracker:

* speed: the synthetic scene of ``tracking_kitti.synthetic_speed`` (``n`` agents of mixed
  classes at constant velocity near a moving ego, all detected every frame, σ 0.3 m, in
  ``base_link``), at each ``--agents`` count, and the Protocol D KITTI sequences
  (``--seqs``, their seeded noisy detections). Only ``add_ego_pose`` + ``update`` are
  timed, by process CPU time (``time.process_time``: the machine may be busy) and by wall
  clock. Reported: the median over the rounds of each backend's frames per CPU-second
  and the median of the per-round ratios batched / filterpy.
* agreement: Protocol D (``tracking_kitti.evaluate``: MOTA, IDF1, ID switches) of each
  backend on ``--seqs``, and the largest difference of any state of any track between
  the two backends (the synthetic runs and the KITTI runs).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import tracking_kitti as tk

from tracking.config import TrackerConfig
from tracking.tracker import MultiObjectTracker
from tracking.types import DetectionFrame, EgoPose, Track

BACKENDS = ("batched", "filterpy")
Stream = list[tuple[tuple[EgoPose, ...], DetectionFrame]]  # poses fed before a frame, the frame


def synthetic_scene(n_agents: int, n_frames: int, seed: int = 0) -> Stream:
    """The scene of ``tracking_kitti.synthetic_speed``, each pose fed before its frame."""
    poses, frames = tk.synthetic_scene(n_agents, n_frames, seed)
    return [((pose,), frame) for pose, frame in zip(poses, frames, strict=True)]


def kitti_stream(seq: tk.KittiSequence, seed: int) -> Stream:
    """A Protocol D sequence as the bench feeds it: each pose a frame ahead of its detections."""
    poses = [seq.poses[:2], *((p,) for p in seq.poses[2:]), ()]
    return list(zip(poses, tk.noisy_frames(seq, seed), strict=True))


def timed_run(stream: Stream, config: TrackerConfig) -> tuple[float, float, list[Track]]:
    """CPU and wall seconds of ``add_ego_pose`` + ``update`` over ``stream``; the tracks."""
    gc.collect()
    trk = MultiObjectTracker(config)
    w0, c0 = time.perf_counter(), time.process_time()
    for poses, frame in stream:
        for p in poses:
            trk.add_ego_pose(p)
        trk.update(frame)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return cpu, wall, trk.finish()


def max_state_diff(a: list[Track], b: list[Track]) -> float:
    """Largest |difference| of any state value of two runs' tracks (inf: ids or lengths differ)."""
    if [(t.track_id, len(t.states)) for t in a] != [(t.track_id, len(t.states)) for t in b]:
        return float("inf")
    worst = 0.0
    for ta, tb in zip(a, b, strict=True):
        for sa, sb in zip(ta.states, tb.states, strict=True):
            va, vb = _values(sa), _values(sb)
            if sa.t_ns != sb.t_ns or sa.updated != sb.updated or va.shape != vb.shape:
                return float("inf")
            worst = max(worst, float(np.abs(va - vb).max()))
    return worst


def _values(st: object) -> np.ndarray:
    names = (
        "x_m",
        "y_m",
        "vx_mps",
        "vy_mps",
        "yaw_rad",
        "yaw_rate_rps",
        "length_m",
        "width_m",
        "height_m",
        "z_m",
    )
    return np.array([getattr(st, n) for n in names] + list(st.state_cov))


@dataclass(frozen=True, slots=True)
class SpeedRow:
    """One workload's rounds: frames per CPU-second of each backend, and their ratios."""

    workload: str
    frames: int
    fps_cpu: dict[str, list[float]]  # backend -> per round
    fps_wall: dict[str, list[float]]
    max_diff: float  # largest state difference between the backends

    def median(self, backend: str) -> float:
        return statistics.median(self.fps_cpu[backend])

    @property
    def ratios(self) -> list[float]:
        """Per round: batched / filterpy frames per CPU-second."""
        return [
            b / f for b, f in zip(self.fps_cpu["batched"], self.fps_cpu["filterpy"], strict=True)
        ]


def ab_speed(name: str, streams: list[Stream], config: TrackerConfig, rounds: int) -> SpeedRow:
    """Interleaved rounds of both backends (the order alternates); a round runs every
    stream of ``streams`` (a fresh tracker each): frames per CPU-second of all together."""
    cpu: dict[str, list[float]] = {b: [] for b in BACKENDS}
    wall: dict[str, list[float]] = {b: [] for b in BACKENDS}
    tracks: dict[str, list[Track]] = {b: [] for b in BACKENDS}
    n = sum(len(s) for s in streams)
    for r in range(rounds):
        for be in BACKENDS if r % 2 == 0 else BACKENDS[::-1]:
            cfg = dataclasses.replace(config, filter_backend=be)
            runs = [timed_run(s, cfg) for s in streams]
            cpu[be].append(n / sum(c for c, _, _ in runs))
            wall[be].append(n / sum(w for _, w, _ in runs))
            tracks[be] = [t for _, _, tr in runs for t in tr]
    return SpeedRow(name, n, cpu, wall, max_state_diff(tracks["batched"], tracks["filterpy"]))


def accuracy(data: Path, seqs: list[str], seed: int, config: TrackerConfig) -> dict[str, dict]:
    """Protocol D figures (``tracking_kitti.evaluate``) of each backend: per sequence and total."""
    out = {}
    for be in BACKENDS:
        res = tk.evaluate(
            data, seqs, seed=seed, config=dataclasses.replace(config, filter_backend=be)
        )
        out[be] = {
            r.name: {"mota": r.mota, "idf1": r.idf1, "id_switches": r.id_switches, "gt": r.gt_boxes}
            for r in res
        }
    return out


def _report(rows: list[SpeedRow], acc: dict[str, dict], args: argparse.Namespace) -> str:
    lines = [
        f"filterpy A/B (issue #20), {args.rounds} interleaved rounds, medians; "
        f"frames per CPU-second (process_time) of add_ego_pose + update",
        "",
        "| workload | frames | batched fr/CPU-s | filterpy fr/CPU-s | ratio (median of rounds) "
        "| ratio range | batched fr/s wall | filterpy fr/s wall | max abs state diff |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rt = r.ratios
        lines.append(
            f"| {r.workload} | {r.frames} | {r.median('batched'):,.0f} | "
            f"{r.median('filterpy'):,.0f} | **{statistics.median(rt):.2f}×** | "
            f"{min(rt):.2f}–{max(rt):.2f} | {statistics.median(r.fps_wall['batched']):,.0f} | "
            f"{statistics.median(r.fps_wall['filterpy']):,.0f} | {r.max_diff:.1e} |"
        )
    lines += [
        "",
        "| seq | gt | MOTA batched | MOTA filterpy | IDF1 batched | IDF1 filterpy "
        "| IDsw batched | IDsw filterpy |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, a in acc["batched"].items():
        f = acc["filterpy"][name]
        lines.append(
            f"| {name} | {a['gt']} | {a['mota']:.4f} | {f['mota']:.4f} | {a['idf1']:.4f} | "
            f"{f['idf1']:.4f} | {a['id_switches']} | {f['id_switches']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the A/B and print the table (or JSON)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=tk.DEFAULT_DATA, help="KITTI tracking dir")
    p.add_argument("--seqs", nargs="*", default=["0006", "0012", "0014"], help="KITTI sequences")
    p.add_argument("--agents", type=int, nargs="*", default=[20, 100], help="synthetic agents")
    p.add_argument("--frames", type=int, default=2000, help="frames of each synthetic run")
    p.add_argument("--rounds", type=int, default=7, help="interleaved rounds per workload")
    p.add_argument("--seed", type=int, default=0, help="scene and noise seed")
    p.add_argument("--ctrv", action="store_true", help="CTRV (UKF) for vehicles and cyclists")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = p.parse_args(argv)
    cfg = tk.bench_config(ctrv=args.ctrv)
    rows = [
        ab_speed(
            f"synthetic {n} agents", [synthetic_scene(n, args.frames, args.seed)], cfg, args.rounds
        )
        for n in args.agents
    ]
    try:
        seqs = [tk.load_sequence(args.data, s) for s in args.seqs]
    except tk.KittiError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if seqs:
        streams = [kitti_stream(s, args.seed) for s in seqs]
        names = "+".join(args.seqs) if len(seqs) <= 3 else f"{len(seqs)} seqs"
        rows.append(ab_speed(f"KITTI {names} (Protocol D)", streams, cfg, args.rounds))
    acc = accuracy(args.data, args.seqs, args.seed, cfg) if seqs else {b: {} for b in BACKENDS}
    if args.json:
        doc = {
            "rounds": args.rounds,
            "ctrv": args.ctrv,
            "accuracy": acc,
            "speed": [
                {
                    "workload": r.workload,
                    "frames": r.frames,
                    "fps_cpu": r.fps_cpu,
                    "fps_wall": r.fps_wall,
                    "ratios": r.ratios,
                    "max_state_diff": r.max_diff,
                }
                for r in rows
            ],
        }
        print(json.dumps(doc, indent=2))
    else:
        print(_report(rows, acc, args))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
