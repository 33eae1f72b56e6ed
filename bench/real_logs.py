"""Protocol F (../shared/EVALUATION.md): real KITTI logs end to end, scored against the GT json.

For each selected drive of ``../shared/data/kitti_logs/`` and each log kind

* ``labels``: ``kitti_SSSS.bag`` (ROS 1, labelled boxes in ``velo_link``),
* ``pcnn``: ``kitti_pcnn_SSSS.bag`` (ROS 1, PointRCNN boxes),
* ``aw``: ``kitti_aw_SSSS/`` (rosbag2 MCAP, Autoware ``DetectedObjects``, PointRCNN),
* ``aw_tracks``: ``kitti_aw_tracks_SSSS/`` (rosbag2 MCAP, labelled ``TrackedObjects``),

two kinds of child process run, one after the other (so each reports its own peak RSS):
a raw rewrite of the log (every record read and written to a new MCAP, no decoding;
:func:`replay_throughput.raw_rewrite` for MCAP, rosbags' ROS 1 reader → mcap ``Writer``
for the bags), and, per model (``silm``, ``cv``), :func:`replay.pipeline.run.run` (the
ROS 1 bags with the class map ``1=car,2=truck,3=pedestrian,4=cyclist``).

Then, independently of the tool's metrics, ``/silm/predictions`` of each output is read
back (mcap + ``mcap_ros1``/``mcap_ros2`` decoders) and scored against ``kitti_SSSS_gt.json``:
per prediction stamp t, predicted agents (initial pose) are matched to the GT boxes of
the frame at t (Hungarian on the ground-plane distance, 2 m gate); a matched agent whose
GT object is in all 6 future frames (t + 0.5 s … t + 3 s) is scored: minADE6 / minFDE6
(each minimum over the paths on its own), miss = minFDE6 > 2 m; moving = the GT box moves
>= 1 m from t to t + 3 s; classes from the GT type (Car/Van/Truck/Tram → vehicle,
Pedestrian/Person → pedestrian, Cyclist → cyclist). Aggregates pool the agents of all
selected drives (mean over agents, not of per-drive means).

The tool's own minFDE (``/silm/metrics`` per agent) is set beside the GT one over the
agents the tool scored (joined by object id and stamp), and its overall figure beside
the GT one over all matched agents. Run::

    .venv/bin/python bench/real_logs.py --split val [--kinds labels,aw_tracks]
        [--models silm,cv] [--out DIR] [--json [PATH]]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LOGS = ROOT / ".." / "shared" / "data" / "kitti_logs"
VAL = ("0001", "0006", "0008", "0010", "0012", "0013", "0014", "0015")  # as AB3DMOT
TRAIN = tuple(f"{i:04d}" for i in range(16) if f"{i:04d}" not in VAL)
KINDS = ("labels", "pcnn", "aw", "aw_tracks")
MODELS = ("silm", "cv")
CLASSES = ("vehicle", "pedestrian", "cyclist")
GATE_M = 2.0  # prediction-to-GT match gate at the prediction time (m)
MISS_M = 2.0  # miss when minFDE6 exceeds this (m)
MOVING_M = 1.0  # GT moves at least this far from t to t + horizon (m)
FUTURE_STEPS = 6
GT_TYPE = {
    "car": "vehicle",
    "van": "vehicle",
    "truck": "vehicle",
    "tram": "vehicle",
    "bus": "vehicle",
    "pedestrian": "pedestrian",
    "person": "pedestrian",
    "person_sitting": "pedestrian",
    "cyclist": "cyclist",
}
FloatArray = npt.NDArray[np.float64]


def log_path(logs: Path, kind: str, seq: str) -> Path:
    """The log of one kind of drive ``seq``."""
    names = {
        "labels": f"kitti_{seq}.bag",
        "pcnn": f"kitti_pcnn_{seq}.bag",
        "aw": f"kitti_aw_{seq}",
        "aw_tracks": f"kitti_aw_tracks_{seq}",
    }
    return logs / names[kind]


# ---------------------------------------------------------------- ground truth
class GtFrame(NamedTuple):
    ids: list[int]  # [U] KITTI track ids
    xy: FloatArray  # [U, 2] box centres, world (= map) frame (m)
    cls: list[str]  # [U] vehicle / pedestrian / cyclist / other
    row: dict[int, int]  # track id -> row


@dataclass(frozen=True)
class GroundTruth:
    """One drive's GT json: frames by index, stamps ``epoch_ns + frame * frame_ns``."""

    epoch_ns: int
    frame_ns: int
    frames: dict[int, GtFrame]

    def frame_at(self, t_ns: int) -> GtFrame | None:
        """The frame stamped ``t_ns`` (within 1 ms), or None."""
        k, rem = divmod(t_ns - self.epoch_ns + self.frame_ns // 2, self.frame_ns)
        if abs(rem - self.frame_ns // 2) > 1_000_000:
            return None
        return self.frames.get(k)


def load_gt(path: Path) -> GroundTruth:
    """Read ``kitti_SSSS_gt.json``."""
    d = json.loads(path.read_text())
    frames = {}
    for f in d["frames"]:
        objs = f["objects"]
        ids = [int(o["track_id"]) for o in objs]
        xy = np.array([[o["x"], o["y"]] for o in objs], dtype=np.float64).reshape(-1, 2)
        cls = [GT_TYPE.get(str(o["type"]).lower(), "other") for o in objs]
        frames[int(f["frame"])] = GtFrame(ids, xy, cls, {i: r for r, i in enumerate(ids)})
    return GroundTruth(int(d["epoch_ns"]), round(1e9 / float(d["rate_hz"])), frames)


# ---------------------------------------------------------------- the output MCAP
class PredAgent(NamedTuple):
    key: bytes  # object id (16-byte UUID)
    xy0: FloatArray  # [2] initial position, map (m)
    paths: FloatArray  # [M, F, 2] future positions, map (m)
    step_ns: int  # time between path points


def _stamp_ns(header: Any) -> int:
    s = header.stamp
    if hasattr(s, "nanosec"):  # ROS 2
        return int(s.sec) * 1_000_000_000 + int(s.nanosec)
    return int(s.secs) * 1_000_000_000 + int(s.nsecs)  # ROS 1


def _dur_ns(d: Any) -> int:
    if hasattr(d, "nanosec"):
        return int(d.sec) * 1_000_000_000 + int(d.nanosec)
    return int(d.secs) * 1_000_000_000 + int(d.nsecs)


def _uuid(obj: Any) -> bytes:
    return bytes(bytearray(getattr(obj, "uuid", obj)))  # ROS 2 UUID msg, ROS 1 uint8[16]


def _pred_agent(o: Any) -> PredAgent:
    kin = o.kinematics
    p0 = kin.initial_pose_with_covariance.pose.position
    xy0 = np.array([p0.x, p0.y], dtype=np.float64)
    paths, step = [], 0
    for pp in kin.predicted_paths:
        xy = np.array([[q.position.x, q.position.y] for q in pp.path], dtype=np.float64)
        if len(xy) > FUTURE_STEPS and np.allclose(xy[0], xy0, atol=1e-6):
            xy = xy[1:]  # the path starts at the current position
        paths.append(xy[:FUTURE_STEPS])
        step = _dur_ns(pp.time_step)
    arr = np.stack(paths) if paths else np.zeros((0, FUTURE_STEPS, 2))  # [M, F, 2]
    return PredAgent(_uuid(o.object_id), xy0, arr, step)


def read_output(path: Path) -> tuple[dict[int, list[PredAgent]], dict[tuple[int, bytes], float]]:
    """``/silm/predictions`` by stamp, and the tool's per-agent minFDE by (stamp, object id)."""
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory as Ros1Decoder
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoder

    preds: dict[int, list[PredAgent]] = {}
    tool: dict[tuple[int, bytes], float] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[Ros1Decoder(), Ros2Decoder()])
        for _, ch, _, msg in reader.iter_decoded_messages(
            topics=["/silm/predictions", "/silm/metrics"]
        ):
            t_ns = _stamp_ns(msg.header)
            if ch.topic == "/silm/predictions":
                preds.setdefault(t_ns, []).extend(_pred_agent(o) for o in msg.objects)
                continue
            for a in getattr(msg, "agents", []):  # fields read by name (the format may grow)
                tool[(t_ns, _uuid(a.object_id))] = float(a.min_fde_m)
    return preds, tool


# ---------------------------------------------------------------- scoring against the GT
@dataclass(frozen=True)
class AgentRow:
    """One predicted agent at one stamp, scored against the GT json."""

    t_ns: int
    key: str  # object id (hex)
    matched: bool
    gt_id: int  # KITTI track id (-1: unmatched)
    cls: str  # GT class ('' unmatched)
    scored: bool  # matched and its GT object in all future frames
    moving: bool
    min_ade_m: float
    min_fde_m: float
    tool_fde_m: float | None  # the tool's own minFDE (/silm/metrics), where it scored it


def _match(xy_pred: FloatArray, xy_gt: FloatArray) -> dict[int, int]:
    """Prediction row -> GT row: Hungarian on the ground-plane distance, gated."""
    if len(xy_pred) == 0 or len(xy_gt) == 0:
        return {}
    d = np.linalg.norm(xy_pred[:, None, :] - xy_gt[None, :, :], axis=-1)  # [P, G]
    r, c = linear_sum_assignment(np.where(d <= GATE_M, d, 1e6))
    return {int(i): int(j) for i, j in zip(r, c, strict=True) if d[i, j] <= GATE_M}


def _future(gt: GroundTruth, t_ns: int, step_ns: int, track: int) -> FloatArray | None:
    """[F, 2] GT positions at t + k·step (k = 1..F), or None when any is missing."""
    out = []
    for k in range(1, FUTURE_STEPS + 1):
        fr = gt.frame_at(t_ns + k * step_ns)
        if fr is None or track not in fr.row:
            return None
        out.append(fr.xy[fr.row[track]])
    return np.array(out)


def _row(
    gt: GroundTruth,
    t_ns: int,
    a: PredAgent,
    fr: GtFrame | None,
    j: int | None,
    tool: dict[tuple[int, bytes], float],
) -> AgentRow:
    tool_fde = tool.get((t_ns, a.key))
    nan = float("nan")
    if fr is None or j is None:
        return AgentRow(t_ns, a.key.hex(), False, -1, "", False, False, nan, nan, tool_fde)
    track = fr.ids[j]
    truth = _future(gt, t_ns, a.step_ns, track) if len(a.paths) else None
    if truth is None:
        return AgentRow(t_ns, a.key.hex(), True, track, fr.cls[j], False, False, nan, nan, tool_fde)
    err = np.linalg.norm(a.paths - truth[None], axis=-1)  # [M, F]
    moving = bool(np.linalg.norm(truth[-1] - fr.xy[j]) >= MOVING_M)
    return AgentRow(
        t_ns,
        a.key.hex(),
        True,
        track,
        fr.cls[j],
        True,
        moving,
        float(err.mean(axis=1).min()),
        float(err[:, -1].min()),
        tool_fde,
    )


def score_output(path: Path, gt: GroundTruth) -> list[AgentRow]:
    """Every predicted agent of an output MCAP, scored against the GT."""
    preds, tool = read_output(path)
    rows: list[AgentRow] = []
    for t_ns in sorted(preds):
        agents, fr = preds[t_ns], gt.frame_at(t_ns)
        xy = np.array([a.xy0 for a in agents]).reshape(-1, 2)
        pairs = _match(xy, fr.xy) if fr is not None else {}
        rows.extend(_row(gt, t_ns, a, fr, pairs.get(i), tool) for i, a in enumerate(agents))
    return rows


def _stats(rows: list[AgentRow]) -> dict[str, Any]:
    n = len(rows)
    if n == 0:
        return {"n": 0, "min_ade_m": None, "min_fde_m": None, "miss_rate": None}
    fde = np.array([r.min_fde_m for r in rows])
    return {
        "n": n,
        "min_ade_m": float(np.mean([r.min_ade_m for r in rows])),
        "min_fde_m": float(fde.mean()),
        "miss_rate": float(np.mean(fde > MISS_M)),
    }


def _mean(v: Iterable[float]) -> float | None:
    a = list(v)
    return float(np.mean(a)) if a else None


def aggregate(rows: list[AgentRow], tool_metrics: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled figures of agent rows (one kind × model over the drives); ``tool_metrics``:
    the runs' ``summary.metrics`` (for the tool's overall minFDE, weighted by its counts)."""
    n, matched = len(rows), sum(r.matched for r in rows)
    scored = [r for r in rows if r.scored]
    moving = [r for r in scored if r.moving]
    per_class = {
        c: {
            "all": _stats([r for r in scored if r.cls == c]),
            "moving": _stats([r for r in moving if r.cls == c]),
        }
        for c in CLASSES
    }
    both = [r for r in scored if r.tool_fde_m is not None]
    tool_only = [r.tool_fde_m for r in rows if r.tool_fde_m is not None and not r.scored]
    tool_n = sum(int(m["overall"]["scored"] or 0) for m in tool_metrics)
    tool_all = (
        (
            sum(
                int(m["overall"]["scored"] or 0) * float(m["overall"]["min_fde_m"] or 0.0)
                for m in tool_metrics
            )
            / tool_n
        )
        if tool_n
        else None
    )
    gt_all = _stats(scored)["min_fde_m"]
    tool_fde = _mean(r.tool_fde_m for r in both if r.tool_fde_m is not None)
    gt_fde = _mean(r.min_fde_m for r in both)
    return {
        "predicted": n,
        "matched": matched,
        "match_share": matched / n if n else None,
        "unmatched_share": (n - matched) / n if n else None,
        "all": _stats(scored),
        "moving": _stats(moving),
        "per_class": per_class,
        "agreement": {
            "tool_scored": sum(r.tool_fde_m is not None for r in rows),
            "tool_scored_gt_scored": len(both),
            "tool_only_min_fde_m": _mean(tool_only),  # scored by the tool, not by the GT
            "tool_min_fde_m": tool_fde,
            "gt_min_fde_m": gt_fde,
            "diff_m": None if tool_fde is None or gt_fde is None else tool_fde - gt_fde,
            "tool_overall_scored": tool_n,
            "tool_overall_min_fde_m": tool_all,
            "gt_all_matched_min_fde_m": gt_all,
            "overall_diff_m": None if tool_all is None or gt_all is None else tool_all - gt_all,
        },
    }


# ---------------------------------------------------------------- the child processes
def _peak_rss_mb() -> float:
    """This process's peak resident set (MB): ``VmHWM`` (starts afresh at exec)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def raw_rewrite_ros1(src: Path, dst: Path) -> int:
    """Every message of a ROS 1 bag, raw bytes (rosbags), into a new MCAP; returns messages."""
    from mcap.writer import CompressionType, Writer
    from rosbags.rosbag1 import Reader

    n = 0
    with Reader(src) as reader, dst.open("wb") as g:
        w = Writer(g, chunk_size=4 * 1024 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="ros1", library="bench/real_logs.py")
        chan: dict[int, int] = {}
        for conn in reader.connections:
            name = conn.msgtype.replace("/msg/", "/")
            sid = w.register_schema(name, "ros1msg", conn.msgdef.data.encode())
            chan[conn.id] = w.register_channel(conn.topic, "ros1", sid, {"md5sum": conn.digest})
        for conn, t_ns, raw in reader.messages():
            w.add_message(chan[conn.id], t_ns, raw, t_ns)
            n += 1
        w.finish()
    return n


def _child(argv: list[str]) -> dict[str, Any]:
    """``raw LOG OUT`` or ``run LOG OUT MODEL`` (timed after the imports)."""
    if argv[0] == "raw":
        log, out = Path(argv[1]), Path(argv[2])
        from replay_throughput import raw_rewrite  # bench/ is this script's sys.path[0]

        t0 = time.perf_counter()
        n = (
            raw_rewrite_ros1(log, out)
            if log.suffix == ".bag"
            else raw_rewrite(next(log.glob("*.mcap")), out)
        )
        return {"wall_s": time.perf_counter() - t0, "messages": n, "peak_rss_mb": _peak_rss_mb()}
    log, out, model = Path(argv[1]), Path(argv[2]), argv[3]
    from replay.pipeline.config import RunConfig
    from replay.pipeline.run import run
    from tracking.types import AgentClass

    cmap = (
        {
            1: AgentClass.VEHICLE,
            2: AgentClass.VEHICLE,
            3: AgentClass.PEDESTRIAN,
            4: AgentClass.CYCLIST,
        }
        if log.suffix == ".bag"
        else {}
    )
    s = run(RunConfig(inputs=(log,), output=out, force=True, model=model, class_map=cmap))
    return {"summary": s.as_dict(), "peak_rss_mb": _peak_rss_mb()}


def _run_child(args: list[str]) -> dict[str, Any]:
    res = subprocess.run(
        [sys.executable, __file__, "--child", *args],
        capture_output=True,
        text=True,
        env=dict(os.environ),
    )
    if res.returncode != 0:
        raise RuntimeError(f"child {args} failed:\n{res.stderr[-4000:]}")
    out: dict[str, Any] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


# ---------------------------------------------------------------- the driver
def bench(
    logs: Path, seqs: list[str], kinds: list[str], models: list[str], out: Path
) -> dict[str, Any]:
    """Run, rewrite and score every (drive, kind, model); returns the JSON-ready results."""
    runs: list[dict[str, Any]] = []
    pooled: dict[tuple[str, str], list[AgentRow]] = defaultdict(list)
    tool: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for seq in seqs:
        gt = load_gt(logs / f"kitti_{seq}_gt.json")
        for kind in kinds:
            log = log_path(logs, kind, seq)
            raw_out = out / f"{kind}_{seq}.raw.mcap"
            raw = _run_child(["raw", str(log), str(raw_out)])
            raw_out.unlink(missing_ok=True)
            for model in models:
                out_path = out / f"{kind}_{seq}.{model}.silm.mcap"
                res = _run_child(["run", str(log), str(out_path), model])
                s = res["summary"]
                rows = score_output(out_path, gt)
                pooled[(kind, model)].extend(rows)
                tool[(kind, model)].append(s["metrics"])
                run = {
                    "seq": seq,
                    "kind": kind,
                    "model": model,
                    "log": str(log),
                    "output": str(out_path),
                    "log_duration_s": s["log_duration_s"],
                    "wall_s": s["wall_s"],
                    "realtime_factor": s["realtime_factor"],
                    "peak_rss_mb": res["peak_rss_mb"],
                    "worker_private_mb": s["worker_private_mb"],
                    "raw_wall_s": raw["wall_s"],
                    "raw_peak_rss_mb": raw["peak_rss_mb"],
                    "agents_predicted": s["agents_predicted"],
                    "agents_scored": s["agents_scored"],
                    "scoring": s["scoring"],
                    "tool_metrics": s["metrics"],
                    "problems": s["problems"],
                    "gt": aggregate(rows, [s["metrics"]]),
                    "rows": [list(astuple(r)) for r in rows],
                }
                runs.append(run)
                print(_run_line(run), file=sys.stderr, flush=True)
    totals = [
        {
            "kind": k,
            "model": m,
            "logs": len(tool[(k, m)]),
            "wall_s": sum(r["wall_s"] for r in runs if (r["kind"], r["model"]) == (k, m)),
            "log_duration_s": sum(
                r["log_duration_s"] for r in runs if (r["kind"], r["model"]) == (k, m)
            ),
            **aggregate(pooled[(k, m)], tool[(k, m)]),
        }
        for k in kinds
        for m in models
    ]
    return {"seqs": seqs, "kinds": kinds, "models": models, "runs": runs, "totals": totals}


# ---------------------------------------------------------------- tables
def _f(v: Any, fmt: str = ".3f") -> str:
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f} %"


def _run_line(r: dict[str, Any]) -> str:
    g = r["gt"]
    return (
        f"{r['seq']} {r['kind']:9s} {r['model']:4s} wall {r['wall_s']:6.2f} s "
        f"RT× {_f(r['realtime_factor'], '.1f')} raw {r['raw_wall_s']:.2f} s "
        f"predicted {g['predicted']} matched {_pct(g['match_share'])} "
        f"scored {g['all']['n']} minFDE6 {_f(g['all']['min_fde_m'])} "
        f"tool−GT {_f(g['agreement']['diff_m'], '+.4f')} m"
    )


def _cells(s: dict[str, Any]) -> str:
    return f"{s['n']} | {_f(s['min_ade_m'])} | {_f(s['min_fde_m'])} | {_f(s['miss_rate'])}"


def tables(res: dict[str, Any]) -> str:
    """The Markdown tables of :func:`bench` results."""
    out = [
        f"Protocol F, seqs {','.join(res['seqs'])}",
        "",
        "| kind | model | logs | predicted | matched | unmatched | scored | minADE6 | "
        "minFDE6 | MR | moving | minADE6 mov | minFDE6 mov | MR mov | wall s | RT× |",
        "|---" * 16 + "|",
    ]
    for t in res["totals"]:
        rt = t["log_duration_s"] / t["wall_s"] if t["wall_s"] else None
        out.append(
            f"| {t['kind']} | {t['model']} | {t['logs']} | {t['predicted']} "
            f"| {_pct(t['match_share'])} | {_pct(t['unmatched_share'])} "
            f"| {_cells(t['all'])} | {_cells(t['moving'])} | {t['wall_s']:.1f} "
            f"| {_f(rt, '.1f')} |"
        )
    out += [
        "",
        "| kind | model | class | scored | minADE6 | minFDE6 | MR | moving | "
        "minADE6 mov | minFDE6 mov | MR mov |",
        "|---" * 11 + "|",
    ]
    for t in res["totals"]:
        for c in CLASSES:
            pc = t["per_class"][c]
            out.append(
                f"| {t['kind']} | {t['model']} | {c} | {_cells(pc['all'])} "
                f"| {_cells(pc['moving'])} |"
            )
    out += [
        "",
        "Tool's own minFDE vs the GT json (target: agree to 0.02 m)",
        "",
        "| kind | model | tool scored | of them GT-scored | tool minFDE | GT minFDE | Δ "
        "| tool-only minFDE | tool overall (n) | GT all matched (n) | Δ |",
        "|---" * 11 + "|",
    ]
    for t in res["totals"]:
        a = t["agreement"]
        out.append(
            f"| {t['kind']} | {t['model']} | {a['tool_scored']} "
            f"| {a['tool_scored_gt_scored']} | {_f(a['tool_min_fde_m'])} "
            f"| {_f(a['gt_min_fde_m'])} | {_f(a['diff_m'], '+.4f')} "
            f"| {_f(a['tool_only_min_fde_m'])} "
            f"| {_f(a['tool_overall_min_fde_m'])} ({a['tool_overall_scored']}) "
            f"| {_f(a['gt_all_matched_min_fde_m'])} ({t['all']['n']}) "
            f"| {_f(a['overall_diff_m'], '+.4f')} |"
        )
    out += [
        "",
        "| seq | kind | model | log s | wall s | RT× | peak RSS MB | worker MB "
        "| raw rewrite s | raw RSS MB | wall / raw |",
        "|---" * 11 + "|",
    ]
    for r in res["runs"]:
        out.append(
            f"| {r['seq']} | {r['kind']} | {r['model']} | {r['log_duration_s']:.1f} "
            f"| {r['wall_s']:.2f} | {_f(r['realtime_factor'], '.1f')} "
            f"| {r['peak_rss_mb']:.0f} | {_f(r['worker_private_mb'], '.0f')} "
            f"| {r['raw_wall_s']:.3f} | {r['raw_peak_rss_mb']:.0f} "
            f"| {r['wall_s'] / r['raw_wall_s']:.1f} |"
        )
    return "\n".join(out)


def _seqs(ns: argparse.Namespace) -> list[str]:
    if ns.seqs:
        return [s.strip().zfill(4) for s in ns.seqs.split(",") if s.strip()]
    return list({"val": VAL, "train": TRAIN, "all": VAL + TRAIN}[ns.split])


def _names(text: str, allowed: tuple[str, ...], what: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise SystemExit(f"--{what}: {', '.join(bad) or 'none given'}; one of {allowed}")
    return names


def main(argv: list[str] | None = None) -> int:
    """Entry point (also the child process: ``--child raw|run ...``)."""
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--child"]:
        print(json.dumps(_child(args[1:])))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=Path, default=DEFAULT_LOGS)
    sel = ap.add_mutually_exclusive_group()
    sel.add_argument("--seqs", help="comma-separated drives, e.g. 0001,0006")
    sel.add_argument("--split", choices=("val", "train", "all"), default="val")
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--out", type=Path, help="keep the outputs here (default: a temp dir)")
    ap.add_argument(
        "--json",
        nargs="?",
        const="-",
        metavar="PATH",
        help="dump everything as JSON (to PATH, or stdout instead of the tables)",
    )
    ns = ap.parse_args(args)
    kinds, models = _names(ns.kinds, KINDS, "kinds"), _names(ns.models, MODELS, "models")
    with tempfile.TemporaryDirectory() as tmp:
        out = ns.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        res = bench(ns.logs, _seqs(ns), kinds, models, out)
        res["bench_wall_s"] = time.perf_counter() - t0
    from replay.json_safe import dumps

    res["rows_fields"] = [f.name for f in fields(AgentRow)]  # the columns of runs[].rows
    if ns.json == "-":
        print(dumps(res, indent=1))
        return 0
    if ns.json:
        Path(ns.json).write_text(dumps(res, indent=1))
    print(tables(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
