"""Protocol E (../shared/EVALUATION.md): ``replay run`` throughput against a raw MCAP rewrite.

For each log length (15 s, 60 s, 240 s by default) and with/without the
``sensor_msgs/PointCloud2`` channel (20,000 points, x/y/z/intensity float32,
10 Hz), the project's generator writes a 10 Hz, 50-agent log; then two child
processes run on it, one after the other:

* ``raw``: every record read and written again with the ``mcap`` library (no
  decoding), same chunk size and compression as the replay output;
* ``replay``: :func:`replay.pipeline.run.run` (model load, tracking,
  prediction, scoring, writing; the input hash included).

With ``--baseline-src DIR`` (a checkout of another commit, e.g. made with
``git archive <commit> | tar -x -C DIR``) a third child, ``base``, runs the same
replay with the packages imported from ``DIR`` (``PYTHONPATH``), so the
before/after figures come from one invocation on the same machine load. With
``--repeat N`` every child runs N times (the replays interleaved) and the
fastest run is reported (``walls_s`` in the JSON keeps them all).

Each child reports its wall time and CPU time (after imports; the CPU time
is the steadier figure on a shared machine; for the replay also the main
thread's own CPU time, ``main_cpu_s``) and its peak RSS (``VmHWM``). A replay's
prediction worker process (``RunConfig.predict_worker``) is reported apart: its CPU
time (``worker_cpu_s``, also counted in ``cpu_s``; the children's, so also the few ms of
a helper command a library may start) and its private memory at the end of the run
(``worker_private_mb``: what it adds to the replay's RSS; the pages it still shares with
the replay since the fork are in the replay's).
Printed: ratio replay/raw, messages per second, real-time factor (log
duration / replay wall time), peak memory, and the growth of both
with log length.

Issue #19 adds two sets of rows, timed the same way (raw, ``base``, replay children):

* ``--dense``: the dense variant (``bench/dense_log.py``): 60 s, 10 Hz, the 50 moving
  agents and the point cloud, plus 90 parked cars and standing people, all in range of
  every frame; the table's head gives the detections a frame and the static share.
* ``--kitti DIR`` (by default ``../shared/data/kitti_logs`` when it is there, so a plain
  run times them too; ``--no-kitti`` not): every log there, real drives, ``--logs
  PATTERN`` for some of them; ``--kitti-only`` for these rows alone. ``raw`` is what a plain
  converter to MCAP does, per kind, with no decoding: a ROS 1 ``.bag``
  (``kitti_SSSS.bag``, ``kitti_pcnn_SSSS.bag``) or a rosbag2 directory (``kitti_aw_SSSS``,
  ``kitti_aw_tracks_SSSS``; MCAP storage) is read with rosbags (``rosbag1.Reader`` /
  ``rosbag2.Reader``, the readers ``replay run`` opens them with) and every message's
  raw bytes are written to a new MCAP (mcap ``Writer``, the connection's embedded
  definition as the schema); an ``.mcap`` file is rewritten as above. The ROS 1 bags
  run with the class map ``1=car,2=truck,3=pedestrian,4=cyclist`` (their README), as
  ``bench/real_logs.py`` runs them. Per log: duration, replay wall, RT× (the run
  summary's ``realtime_factor``: log duration / ``wall_s``), raw wall, ratio replay/raw
  (the two children's walls), peak RSS, worker private memory; then per code and kind
  the min/median RT×, the median and max ratio, the max worker memory. A log whose
  child fails is reported as failed and the rest still run.

The imports of every child are done before its timing starts (for ``raw``: mcap and
rosbags). Run::

    .venv/bin/python bench/replay_throughput.py [--durations 15 60 240] [--model cv|silm]
        [--baseline-src DIR] [--repeat N] [--no-cloud | --cloud-only]
        [--dense] [--kitti DIR | --no-kitti] [--logs PATTERN ...]
        [--no-synthetic | --kitti-only] [--json PATH]
"""

from __future__ import annotations

import argparse
import fnmatch
import importlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CHUNK_SIZE = 4 * 1024 * 1024
ROOT = Path(__file__).resolve().parents[1]
DEFAULT_KITTI = ROOT.parent / "shared" / "data" / "kitti_logs"
KITTI_CLASS_MAP = "1=car,2=truck,3=pedestrian,4=cyclist"  # the ROS 1 bags' ids (their README)
ROS2_SCHEMA_ENCODING = {"MSG": "ros2msg", "IDL": "ros2idl"}  # rosbags' MessageDefinitionFormat


def raw_rewrite(src: Path, dst: Path) -> int:
    """Copy every schema, channel, message, metadata and attachment record; returns messages."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    n = 0
    with src.open("rb") as f, dst.open("wb") as g:
        reader = make_reader(f)
        header = reader.get_header()
        w = Writer(g, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        w.start(profile=header.profile, library=header.library)
        schema_ids: dict[int, int] = {}
        chan_ids: dict[int, int] = {}
        for schema, ch, msg in reader.iter_messages(log_time_order=True):
            if ch.id not in chan_ids:
                sid = 0
                if schema is not None:
                    if schema.id not in schema_ids:
                        schema_ids[schema.id] = w.register_schema(
                            schema.name, schema.encoding, schema.data
                        )
                    sid = schema_ids[schema.id]
                chan_ids[ch.id] = w.register_channel(
                    ch.topic, ch.message_encoding, sid, ch.metadata
                )
            w.add_message(chan_ids[ch.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
            n += 1
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()
    return n


def is_rosbag(log: Path) -> bool:
    """A ROS 1 ``.bag`` or a rosbag2 directory (read with rosbags), not an MCAP file."""
    return log.suffix == ".bag" or (log / "metadata.yaml").is_file()


def raw_rewrite_rosbag(src: Path, dst: Path) -> int:
    """Every message of a ROS 1 bag or rosbag2 directory, read with rosbags as raw bytes
    (no decoding), written to a new MCAP in the reader's (log time) order; returns messages.

    Each connection becomes a channel whose schema is its embedded definition
    (``ros1msg``, or ``ros2msg``/``ros2idl``); the bag's own indexes and metadata are
    not copied.
    """
    from mcap.writer import CompressionType, Writer
    from rosbags.rosbag1 import Reader as Ros1Reader
    from rosbags.rosbag2 import Reader as Ros2Reader

    ros1 = src.suffix == ".bag"
    n = 0
    with Ros1Reader(src) if ros1 else Ros2Reader(src) as reader, dst.open("wb") as g:
        w = Writer(g, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        w.start(profile="ros1" if ros1 else "ros2", library="bench/replay_throughput.py")
        chan: dict[int, int] = {}
        for conn in reader.connections:
            fmt = "ros1msg" if ros1 else ROS2_SCHEMA_ENCODING.get(conn.msgdef.format.name, "")
            sid = w.register_schema(
                conn.msgtype.replace("/msg/", "/") if ros1 else conn.msgtype,
                fmt,
                conn.msgdef.data.encode(),
            )
            meta = {"md5sum": conn.digest} if ros1 else {}
            chan[conn.id] = w.register_channel(conn.topic, "ros1" if ros1 else "cdr", sid, meta)
        for conn, t_ns, raw in reader.messages():
            w.add_message(chan[conn.id], t_ns, raw, t_ns)
            n += 1
        w.finish()
    return n


def _child(mode: str, log: Path, out: Path, model: str, class_map: str = "") -> dict[str, Any]:
    if mode == "raw":
        readers = ("rosbags.rosbag1", "rosbags.rosbag2") if is_rosbag(log) else ()
        for name in ("mcap.reader", "mcap.writer", *readers):  # out of the timing, as for replay
            importlib.import_module(name)
        t0, c0 = time.perf_counter(), time.process_time()
        n = raw_rewrite_rosbag(log, out) if is_rosbag(log) else raw_rewrite(log, out)
        wall = time.perf_counter() - t0
        extra: dict[str, Any] = {"messages": n}
    else:
        # The replay's own imports are kept out of the timing, as for raw; torch is NOT
        # imported here: the CLI's process never imports it (its prediction worker does,
        # after the fork), and a worker forked from a process that had torch would share
        # torch's pages with it and report ~190 MB less private memory than a user's run.
        from replay.pipeline.config import RunConfig
        from replay.pipeline.run import run
        from tracking.types import parse_class_map

        cmap = parse_class_map(class_map) if class_map else {}  # as ``--class-map``
        t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
        s = run(
            RunConfig(
                inputs=(log,),
                output=out,
                force=True,
                model=model,
                class_map=cmap,
                tune_process=True,
            )
        )  # as the CLI runs it
        wall = time.perf_counter() - t0
        main_cpu = time.thread_time() - m0
        extra = {
            "main_cpu_s": main_cpu,
            "messages": s.messages_in,
            "scenes": s.scenes,
            "batches": s.batches,
            "agents_predicted": s.agents_predicted,
            "agents_scored": s.agents_scored,
            "min_ade_m": s.metrics["overall"]["min_ade_m"],
            "min_fde_m": s.metrics["overall"]["min_fde_m"],
            "miss_rate": s.metrics["overall"]["miss_rate"],
            "log_duration_s": s.log_duration_s,
            "summary_wall_s": s.wall_s,
            "summary_realtime_factor": s.realtime_factor,
            "problems": s.problems,
            "decode_failures": s.decode_failures,
            "worker_private_mb": s.worker_private_mb,
        }
    cpu = time.process_time() - c0
    rss_mb = _peak_rss_mb()
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # the prediction worker, reaped
    return {
        "mode": mode,
        "wall_s": wall,
        "cpu_s": cpu + kids.ru_utime + kids.ru_stime,
        "worker_cpu_s": kids.ru_utime + kids.ru_stime,
        "peak_rss_mb": rss_mb,
        **extra,
    }


def _peak_rss_mb() -> float:
    """This process's peak resident set (MB): ``VmHWM``, which starts afresh at exec.

    (``ru_maxrss`` would carry the parent's peak over the fork.)
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _run_child(
    mode: str, log: Path, out: Path, model: str, src: Path | None = None, class_map: str = ""
) -> dict[str, Any]:
    cmd = [
        sys.executable,
        __file__,
        "--child",
        "raw" if mode == "raw" else "replay",
        str(log),
        str(out),
        "--model",
        model,
        "--class-map",
        class_map,
    ]
    env = dict(os.environ)
    if src is not None:  # the script's own directory comes first on sys.path, then this
        env["PYTHONPATH"] = os.pathsep.join([str(src), env.get("PYTHONPATH", "")]).rstrip(":")
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0:
        raise RuntimeError(f"{mode} child failed on {log}:\n{res.stderr[-4000:]}")
    result: dict[str, Any] = json.loads(res.stdout.strip().splitlines()[-1])
    result["mode"] = mode
    return result


def _generate(path: Path, duration_s: float, agents: int, pointcloud: bool) -> float:
    from replay.generate.scenario import ScenarioConfig, generate
    from replay.generate.writers import write_mcap

    t0 = time.perf_counter()
    sc = generate(
        ScenarioConfig(
            duration_s=duration_s, agents=agents, rate_hz=10.0, pointcloud=pointcloud, seed=0
        )
    )
    write_mcap(sc, path)
    return time.perf_counter() - t0


def _time_log(
    log: Path, model: str, work: Path, baseline: Path | None, repeat: int, class_map: str = ""
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The fastest raw child and, per code (``base`` first, then ``replay``), the fastest
    replay child of ``repeat`` runs on ``log`` (``walls_s``: all of them)."""
    raws = []
    for _ in range(repeat):  # no earlier output to truncate inside the timed copy
        (work / "raw_out.mcap").unlink(missing_ok=True)
        raws.append(_run_child("raw", log, work / "raw_out.mcap", model))
    raw = min(raws, key=lambda r: r["wall_s"])
    runs = [("base", baseline)] if baseline is not None else []
    reps: dict[str, list[dict[str, Any]]] = {m: [] for m, _ in [*runs, ("replay", None)]}
    for _ in range(repeat):  # interleaved, so a load spike hits both codes alike
        for mode, src in [*runs, ("replay", None)]:
            # no earlier output to replace: unlinking a big file would be timed too
            (work / "replay_out.mcap").unlink(missing_ok=True)
            reps[mode].append(
                _run_child(mode, log, work / "replay_out.mcap", model, src, class_map)
            )
    best = {}
    for mode, done in reps.items():
        best[mode] = min(done, key=lambda r: r["wall_s"])  # best of ``repeat``
        best[mode]["walls_s"] = [r["wall_s"] for r in done]
    for p in (work / "raw_out.mcap", work / "replay_out.mcap"):
        p.unlink(missing_ok=True)
    return raw, best


def _rate_row(raw: dict[str, Any], mode: str, rep: dict[str, Any], **case: Any) -> dict[str, Any]:
    return {
        **case,
        "raw": raw,
        "replay": rep,
        "code": mode,
        "ratio": rep["wall_s"] / raw["wall_s"],
        "replay_msgs_per_s": rep["messages"] / rep["wall_s"],
        "realtime_factor": rep["log_duration_s"] / rep["wall_s"],
    }


def bench(
    durations: list[float],
    agents: int,
    model: str,
    work: Path,
    clouds: tuple[bool, ...] = (True, False),
    baseline: Path | None = None,
    repeat: int = 1,
) -> list[dict[str, Any]]:
    """All cases; returns one row per (point cloud, duration[, baseline first])."""
    rows = []
    for pointcloud in clouds:
        for dur in durations:
            log = work / f"e_{int(dur)}s_{'pc' if pointcloud else 'nopc'}.mcap"
            gen_s = _generate(log, dur, agents, pointcloud)
            raw, reps = _time_log(log, model, work, baseline, repeat)
            for mode, rep in reps.items():
                rows.append(
                    _rate_row(
                        raw,
                        mode,
                        rep,
                        case="synthetic",
                        pointcloud=pointcloud,
                        duration_s=dur,
                        agents=agents,
                        log_mb=log.stat().st_size / 1e6,
                        generate_s=gen_s,
                    )
                )
                print(_line(rows[-1]), file=sys.stderr, flush=True)
            log.unlink(missing_ok=True)
    return rows


def bench_dense(
    duration_s: float,
    agents: int,
    static: int,
    model: str,
    work: Path,
    baseline: Path | None = None,
    repeat: int = 1,
) -> list[dict[str, Any]]:
    """The dense variant (``bench/dense_log.py``): one row per code."""
    from dense_log import write_dense_log  # bench/ is this script's sys.path[0]

    log = work / f"e_dense_{int(duration_s)}s.mcap"
    t0 = time.perf_counter()
    made = write_dense_log(log, duration_s, agents, static)
    gen_s = time.perf_counter() - t0
    print(
        f"Dense: {agents} moving agent slots + {static} static objects, "
        f"{made.objects_per_frame:.1f} detections a frame, {made.static_per_frame:.1f} "
        f"static\n{HEADER}",
        file=sys.stderr,
        flush=True,
    )
    raw, reps = _time_log(log, model, work, baseline, repeat)
    rows = []
    for mode, rep in reps.items():
        rows.append(
            _rate_row(
                raw,
                mode,
                rep,
                case="dense",
                pointcloud=True,
                duration_s=duration_s,
                agents=agents,
                static=static,
                objects_per_frame=made.objects_per_frame,
                static_per_frame=made.static_per_frame,
                log_mb=log.stat().st_size / 1e6,
                generate_s=gen_s,
            )
        )
        print(_line(rows[-1]), file=sys.stderr, flush=True)
    log.unlink(missing_ok=True)
    return rows


KITTI_KINDS = (
    ("kitti_pcnn_", "pcnn"),
    ("kitti_aw_tracks_", "aw_tracks"),
    ("kitti_aw_", "aw"),
    ("kitti_", "labels"),
)  # name prefix -> kind, as bench/real_logs.py names them


def log_kind(log: Path) -> str:
    """``labels``, ``pcnn``, ``aw``, ``aw_tracks`` for the KITTI logs, else the format."""
    for prefix, kind in KITTI_KINDS:
        if log.name.startswith(prefix):
            return kind
    return "ros1" if log.suffix == ".bag" else "rosbag2" if is_rosbag(log) else "mcap"


def find_logs(folder: Path, patterns: list[str] | None = None) -> list[Path]:
    """The logs of ``folder`` (``.bag`` and ``.mcap`` files, rosbag2 directories) whose name
    matches one of ``patterns`` (shell style; all when none), by name."""
    logs = [
        p
        for p in sorted(folder.iterdir())
        if p.suffix in (".bag", ".mcap") or (p / "metadata.yaml").is_file()
    ]
    return [p for p in logs if not patterns or any(fnmatch.fnmatch(p.name, q) for q in patterns)]


def _size_mb(log: Path) -> float:
    files = [log] if log.is_file() else [p for p in log.rglob("*") if p.is_file()]
    return sum(p.stat().st_size for p in files) / 1e6


def bench_kitti(
    logs: list[Path], model: str, work: Path, baseline: Path | None = None, repeat: int = 1
) -> list[dict[str, Any]]:
    """Every log beside its raw rewrite: one row per (log, code); a failed log, one row."""
    rows: list[dict[str, Any]] = []
    for log in logs:
        cmap = KITTI_CLASS_MAP if log.suffix == ".bag" else ""
        case = {
            "case": "kitti",
            "log": log.name,
            "kind": log_kind(log),
            "log_mb": _size_mb(log),
            "class_map": cmap,
        }
        try:
            raw, reps = _time_log(log, model, work, baseline, repeat, cmap)
        except RuntimeError as err:  # the child's stderr tail is in the message
            rows.append({**case, "code": "failed", "error": str(err)})
            print(
                f"| {log.name} | FAILED: {str(err).splitlines()[-1]} |", file=sys.stderr, flush=True
            )
            continue
        for mode, rep in reps.items():
            row = _rate_row(raw, mode, rep, **case, duration_s=rep["log_duration_s"])
            row["realtime_factor"] = rep["summary_realtime_factor"]  # the run summary's own
            rows.append(row)
            print(_kitti_line(row), file=sys.stderr, flush=True)
    return rows


def kitti_summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per code, over all logs and per kind: min/median RT×, median/max ratio, max memory."""
    out = []
    done = [r for r in rows if r["case"] == "kitti" and r["code"] != "failed"]
    for code in dict.fromkeys(r["code"] for r in done):
        mine = [r for r in done if r["code"] == code]
        for kind in ["all", *dict.fromkeys(r["kind"] for r in mine)]:
            sel = [r for r in mine if kind in ("all", r["kind"])]
            rt = [r["realtime_factor"] for r in sel]
            worst = max(sel, key=lambda r: r["ratio"])
            fat = max(sel, key=lambda r: r["replay"].get("worker_private_mb") or 0.0)
            out.append(
                {
                    "case": "kitti_summary",
                    "code": code,
                    "kind": kind,
                    "logs": len(sel),
                    "log_s": sum(r["duration_s"] for r in sel),
                    "rt_min": min(rt),
                    "rt_median": statistics.median(rt),
                    "ratio_median": statistics.median(r["ratio"] for r in sel),
                    "ratio_max": worst["ratio"],
                    "ratio_max_log": worst["log"],
                    "worker_mb_max": fat["replay"].get("worker_private_mb"),
                    "worker_mb_max_log": fat["log"]
                    if fat["replay"].get("worker_private_mb")
                    else "",
                    "peak_rss_mb_max": max(r["replay"]["peak_rss_mb"] for r in sel),
                    "with_problems": sum(bool(r["replay"]["problems"]) for r in sel),
                    "failed": sum(
                        r["code"] == "failed" and kind in ("all", r["kind"])
                        for r in rows
                        if r["case"] == "kitti"
                    ),
                }
            )
    return out


def _f(v: float | None, fmt: str) -> str:
    return "–" if v is None else format(v, fmt)


def _kitti_line(r: dict[str, Any]) -> str:
    if r["code"] == "failed":
        return f"| failed | {r['log']} | {r['kind']} | {r['error'].splitlines()[-1]} |"
    rep = r["replay"]
    return (
        f"| {r['code']:6s} | {r['log']} | {r['kind']} | {r['duration_s']:5.1f} "
        f"| {rep['messages']:5d} | {r['log_mb']:5.1f} | {rep['wall_s']:6.2f} "
        f"| {r['realtime_factor']:6.1f} | {r['raw']['wall_s']:6.3f} | {r['ratio']:6.1f} "
        f"| {rep['peak_rss_mb']:5.0f} | {_f(rep.get('worker_private_mb'), '5.0f')} "
        f"| {r['raw']['peak_rss_mb']:5.0f} | {rep['cpu_s']:6.2f} "
        f"| {len(rep['problems'])} |"
    )


KITTI_HEADER = (
    "| code | log | kind | log s | msgs | MB | replay s | RT× | raw s | ratio | replay RSS MB "
    "| worker private MB | raw RSS MB | replay CPU s | problems |\n" + "|---" * 15 + "|"
)
SUMMARY_HEADER = (
    "| code | kind | logs | log s | RT× min | RT× median | ratio median | ratio max (log) "
    "| worker MB max (log) | replay RSS MB max | with problems | failed |\n" + "|---" * 12 + "|"
)


def _summary_line(t: dict[str, Any]) -> str:
    fat = f" ({t['worker_mb_max_log']})" if t["worker_mb_max_log"] else ""
    return (
        f"| {t['code']} | {t['kind']} | {t['logs']} | {t['log_s']:.0f} | {t['rt_min']:.1f} "
        f"| {t['rt_median']:.1f} | {t['ratio_median']:.1f} "
        f"| {t['ratio_max']:.1f} ({t['ratio_max_log']}) "
        f"| {_f(t['worker_mb_max'], '.0f')}{fat} "
        f"| {t['peak_rss_mb_max']:.0f} | {t['with_problems']} | {t['failed']} |"
    )


def _line(r: dict[str, Any]) -> str:
    cloud = "yes" if r["pointcloud"] else "no "
    return (
        f"| {r.get('code', 'replay'):6s} | {cloud} | {r['duration_s']:5.0f} "
        f"| {r['log_mb']:7.1f} "
        f"| {r['raw']['wall_s']:6.2f} | {r['replay']['wall_s']:6.2f} | {r['ratio']:5.2f} "
        f"| {r['replay_msgs_per_s']:7.0f} | {r['realtime_factor']:6.1f} "
        f"| {r['raw']['peak_rss_mb']:6.0f} | {r['replay']['peak_rss_mb']:6.0f} "
        f"| {r['replay'].get('worker_private_mb') or 0.0:6.0f} "
        f"| {r['replay']['cpu_s']:6.2f} | {r['replay'].get('main_cpu_s', float('nan')):6.2f} "
        f"| {r['replay'].get('worker_cpu_s', 0.0):6.2f} "
        f"| {r['replay']['scenes']:4d} "
        f"| {r['replay']['min_ade_m']:.3f} |"
    )


HEADER = (
    "| code | cloud | log s | MB | raw s | replay s | ratio | msg/s | RT× | raw RSS MB "
    "| replay RSS MB | worker private MB | replay CPU s | main thread CPU s | worker CPU s "
    "| scenes | minADE |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def _args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", nargs=3, metavar=("MODE", "LOG", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--class-map", default="", help=argparse.SUPPRESS)  # the child's
    ap.add_argument("--durations", type=float, nargs="+", default=[15.0, 60.0, 240.0])
    ap.add_argument("--agents", type=int, default=50)
    ap.add_argument("--model", choices=("cv", "silm"), default="silm")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON here")
    ap.add_argument("--work-dir", type=Path, help="where the logs go (default: a temp dir)")
    ap.add_argument(
        "--baseline-src",
        type=Path,
        help="also time the replay with the packages imported from this checkout",
    )
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="run each replay this many times (interleaved) and report the fastest",
    )
    cloud = ap.add_mutually_exclusive_group()
    cloud.add_argument("--no-cloud", action="store_true", help="only the log without the cloud")
    cloud.add_argument("--cloud-only", action="store_true", help="only the log with the cloud")
    ap.add_argument("--dense", action="store_true", help="also the dense variant (issue #19)")
    ap.add_argument("--dense-duration", type=float, default=60.0, metavar="S")
    ap.add_argument(
        "--dense-agents",
        type=int,
        default=50,
        metavar="N",
        help="moving agent slots of the dense log",
    )
    ap.add_argument(
        "--dense-static",
        type=int,
        default=90,
        metavar="N",
        help="parked and standing objects of the dense log",
    )
    real = ap.add_mutually_exclusive_group()
    real.add_argument(
        "--kitti",
        type=Path,
        metavar="DIR",
        help=f"time every log of DIR (default {DEFAULT_KITTI}, when present)",
    )
    real.add_argument("--no-kitti", action="store_true", help="no real-log rows")
    ap.add_argument(
        "--logs",
        nargs="+",
        metavar="PATTERN",
        help="only the logs of DIR whose name matches (shell style, e.g. 'kitti_00*')",
    )
    only = ap.add_mutually_exclusive_group()
    only.add_argument(
        "--no-synthetic", action="store_true", help="no rows of the generated logs of --durations"
    )
    only.add_argument(
        "--kitti-only",
        action="store_true",
        help="only the real-log rows (no generated logs, no --dense)",
    )
    return ap.parse_args()


def main() -> int:
    """Entry point (also the child process)."""
    ns = _args()
    if ns.child:
        mode, log, out = ns.child
        print(json.dumps(_child(mode, Path(log), Path(out), ns.model, ns.class_map)))
        return 0
    kitti = None if ns.no_kitti else ns.kitti or (DEFAULT_KITTI if DEFAULT_KITTI.is_dir() else None)
    if ns.kitti_only and kitti is None:
        raise SystemExit(f"--kitti-only: no --kitti DIR given and no {DEFAULT_KITTI}")
    logs = find_logs(kitti, ns.logs) if kitti is not None else []
    if ns.logs and not logs:
        raise SystemExit(f"--logs {' '.join(ns.logs)}: no log of {kitti} matches")
    base = ns.baseline_src.resolve() if ns.baseline_src else None
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(dir=ns.work_dir) as tmp:
        print(
            f"Protocol E, model {ns.model}, {ns.agents} agents, 10 Hz, cpu count {os.cpu_count()}",
            file=sys.stderr,
            flush=True,
        )
        if not (ns.no_synthetic or ns.kitti_only):
            print(HEADER, file=sys.stderr, flush=True)
            clouds = (False,) if ns.no_cloud else (True,) if ns.cloud_only else (True, False)
            rows += bench(ns.durations, ns.agents, ns.model, Path(tmp), clouds, base, ns.repeat)
        if ns.dense and not ns.kitti_only:
            rows += bench_dense(
                ns.dense_duration,
                ns.dense_agents,
                ns.dense_static,
                ns.model,
                Path(tmp),
                base,
                ns.repeat,
            )
        if logs:
            print(
                f"Real logs: {kitti}, {len(logs)} logs\n{KITTI_HEADER}", file=sys.stderr, flush=True
            )
            rows += bench_kitti(logs, ns.model, Path(tmp), base, ns.repeat)
            rows += kitti_summary(rows)
    if ns.json:
        ns.json.write_text(json.dumps(rows, indent=2))
    _print_tables(rows, ns.model)
    return 0


def _print_tables(rows: list[dict[str, Any]], model: str) -> None:
    synthetic = [r for r in rows if r["case"] == "synthetic"]
    dense = [r for r in rows if r["case"] == "dense"]
    real = [r for r in rows if r["case"] == "kitti"]
    if synthetic:
        print(f"Protocol E, model {model}\n{HEADER}")
        print("\n".join(_line(r) for r in synthetic))
    if dense:
        d = dense[0]
        print(
            f"\nProtocol E dense, model {model}: {d['agents']} moving agent slots + "
            f"{d['static']} static objects, {d['objects_per_frame']:.1f} detections a frame, "
            f"{d['static_per_frame'] / d['objects_per_frame']:.0%} static\n{HEADER}"
        )
        print("\n".join(_line(r) for r in dense))
    if real:
        print(f"\nReal logs, model {model}\n{KITTI_HEADER}")
        print("\n".join(_kitti_line(r) for r in real))
        print(
            f"\nReal logs, model {model}: per code and kind "
            f"(targets: RT× >= 50, ratio <= 3, worker <= 150 MB)\n{SUMMARY_HEADER}"
        )
        print("\n".join(_summary_line(r) for r in rows if r["case"] == "kitti_summary"))


if __name__ == "__main__":
    sys.exit(main())
