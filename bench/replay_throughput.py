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
with log length. Run::

    .venv/bin/python bench/replay_throughput.py [--durations 15 60 240] [--model cv|silm]
        [--baseline-src DIR] [--repeat N] [--no-cloud | --cloud-only]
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
from pathlib import Path
from typing import Any

CHUNK_SIZE = 4 * 1024 * 1024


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


def _child(mode: str, log: Path, out: Path, model: str) -> dict[str, Any]:
    if mode == "raw":
        t0, c0 = time.perf_counter(), time.process_time()
        n = raw_rewrite(log, out)
        wall = time.perf_counter() - t0
        extra: dict[str, Any] = {"messages": n}
    else:
        # import costs kept out of the timing, as for raw (the run imports the predictor's
        # modules lazily; where bytecode is not cached they are compiled on each import)
        import torch  # noqa: F401

        import silm.predictor  # noqa: F401
        from replay.pipeline.config import RunConfig
        from replay.pipeline.run import run

        t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
        s = run(RunConfig(inputs=(log,), output=out, force=True, model=model,
                          tune_process=True))  # as the CLI runs it
        wall = time.perf_counter() - t0
        main_cpu = time.thread_time() - m0
        extra = {"main_cpu_s": main_cpu, "messages": s.messages_in, "scenes": s.scenes,
                 "batches": s.batches,
                 "agents_predicted": s.agents_predicted, "agents_scored": s.agents_scored,
                 "min_ade_m": s.metrics["overall"]["min_ade_m"],
                 "min_fde_m": s.metrics["overall"]["min_fde_m"],
                 "miss_rate": s.metrics["overall"]["miss_rate"],
                 "log_duration_s": s.log_duration_s,
                 "worker_private_mb": s.worker_private_mb}  # fmt: skip
    cpu = time.process_time() - c0
    rss_mb = _peak_rss_mb()
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # the prediction worker, reaped
    return {"mode": mode, "wall_s": wall, "cpu_s": cpu + kids.ru_utime + kids.ru_stime,
            "worker_cpu_s": kids.ru_utime + kids.ru_stime, "peak_rss_mb": rss_mb,
            **extra}  # fmt: skip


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
    mode: str, log: Path, out: Path, model: str, src: Path | None = None
) -> dict[str, Any]:
    cmd = [sys.executable, __file__, "--child", "raw" if mode == "raw" else "replay", str(log),
           str(out), "--model", model]  # fmt: skip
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
    sc = generate(ScenarioConfig(duration_s=duration_s, agents=agents, rate_hz=10.0,
                                 pointcloud=pointcloud, seed=0))  # fmt: skip
    write_mcap(sc, path)
    return time.perf_counter() - t0


def bench(durations: list[float], agents: int, model: str, work: Path,
          clouds: tuple[bool, ...] = (True, False), baseline: Path | None = None,
          repeat: int = 1) -> list[dict[str, Any]]:  # fmt: skip
    """All cases; returns one row per (point cloud, duration[, baseline first])."""
    rows = []
    for pointcloud in clouds:
        for dur in durations:
            log = work / f"e_{int(dur)}s_{'pc' if pointcloud else 'nopc'}.mcap"
            gen_s = _generate(log, dur, agents, pointcloud)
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
                    reps[mode].append(_run_child(mode, log, work / "replay_out.mcap", model, src))
            for mode, done in reps.items():
                rep = min(done, key=lambda r: r["wall_s"])  # best of ``repeat``
                rep["walls_s"] = [r["wall_s"] for r in done]
                rows.append({
                    "pointcloud": pointcloud, "duration_s": dur, "agents": agents,
                    "log_mb": log.stat().st_size / 1e6, "generate_s": gen_s, "raw": raw,
                    "replay": rep, "code": mode, "ratio": rep["wall_s"] / raw["wall_s"],
                    "replay_msgs_per_s": rep["messages"] / rep["wall_s"],
                    "realtime_factor": rep["log_duration_s"] / rep["wall_s"],
                })  # fmt: skip
                print(_line(rows[-1]), file=sys.stderr, flush=True)
            for p in (log, work / "raw_out.mcap", work / "replay_out.mcap"):
                p.unlink(missing_ok=True)
    return rows


def _line(r: dict[str, Any]) -> str:
    cloud = "yes" if r["pointcloud"] else "no "
    return (f"| {r.get('code', 'replay'):6s} | {cloud} | {r['duration_s']:5.0f} "
            f"| {r['log_mb']:7.1f} "
            f"| {r['raw']['wall_s']:6.2f} | {r['replay']['wall_s']:6.2f} | {r['ratio']:5.2f} "
            f"| {r['replay_msgs_per_s']:7.0f} | {r['realtime_factor']:6.1f} "
            f"| {r['raw']['peak_rss_mb']:6.0f} | {r['replay']['peak_rss_mb']:6.0f} "
            f"| {r['replay'].get('worker_private_mb') or 0.0:6.0f} "
            f"| {r['replay']['cpu_s']:6.2f} | {r['replay'].get('main_cpu_s', float('nan')):6.2f} "
            f"| {r['replay'].get('worker_cpu_s', 0.0):6.2f} "
            f"| {r['replay']['scenes']:4d} "
            f"| {r['replay']['min_ade_m']:.3f} |")  # fmt: skip


HEADER = (
    "| code | cloud | log s | MB | raw s | replay s | ratio | msg/s | RT× | raw RSS MB "
    "| replay RSS MB | worker private MB | replay CPU s | main thread CPU s | worker CPU s "
    "| scenes | minADE |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def main() -> int:
    """Entry point (also the child process)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", nargs=3, metavar=("MODE", "LOG", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--durations", type=float, nargs="+", default=[15.0, 60.0, 240.0])
    ap.add_argument("--agents", type=int, default=50)
    ap.add_argument("--model", choices=("cv", "silm"), default="silm")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON here")
    ap.add_argument("--work-dir", type=Path, help="where the logs go (default: a temp dir)")
    ap.add_argument("--baseline-src", type=Path,
                    help="also time the replay with the packages imported from this checkout")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run each replay this many times (interleaved) and report the fastest")
    cloud = ap.add_mutually_exclusive_group()
    cloud.add_argument("--no-cloud", action="store_true", help="only the log without the cloud")
    cloud.add_argument("--cloud-only", action="store_true", help="only the log with the cloud")
    ns = ap.parse_args()
    if ns.child:
        mode, log, out = ns.child
        print(json.dumps(_child(mode, Path(log), Path(out), ns.model)))
        return 0
    with tempfile.TemporaryDirectory(dir=ns.work_dir) as tmp:
        print(f"Protocol E, model {ns.model}, {ns.agents} agents, 10 Hz, cpu count "
              f"{os.cpu_count()}\n{HEADER}", file=sys.stderr, flush=True)  # fmt: skip
        clouds = (False,) if ns.no_cloud else (True,) if ns.cloud_only else (True, False)
        base = ns.baseline_src.resolve() if ns.baseline_src else None
        rows = bench(ns.durations, ns.agents, ns.model, Path(tmp), clouds, base, ns.repeat)
    if ns.json:
        ns.json.write_text(json.dumps(rows, indent=2))
    print(HEADER)
    for r in rows:
        print(_line(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
