"""``run(config)``: log in → detections → tracks → histories → SILM → predictions → log out.

The only module that joins all three rooms. One streaming pass over the log:
every input message is copied raw (through the reorder buffer), the role
channels are decoded and fed to the tracker, prediction times are sampled at
the prediction rate, batched through the predictor, scored once their future
is in, and written back as ``/silm/`` messages.

An indexed MCAP input has its chunks copied whole, byte for byte
(:mod:`replay.sinks.mcap_copy`); other inputs are copied message by message.
The model's forward passes run in a forked worker process or a worker thread
(:mod:`replay.pipeline.stage`, :mod:`replay.pipeline.worker`).
Either way the output messages are the same. The input is checked before the stream and
the result after it by :mod:`replay.pipeline.checks`.
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable

from mcap.records import Schema

from replay import ReplayError
from replay.decode.probe import probe_frames
from replay.decode.roles import find_roles, require_roles
from replay.decode.typestore import MessageDecoder
from replay.encode import Encoder
from replay.pipeline import model
from replay.pipeline.alloc import keep_freed_memory
from replay.pipeline.checks import (
    AugmentedInputError,
    FramePlacementError,
    NothingPredictedError,
    check_result,
    placement,
    refuse_augmented,
)
from replay.pipeline.config import RunConfig
from replay.pipeline.emit import Emitter
from replay.pipeline.loop import Stepper
from replay.pipeline.model import SWITCH_S, PredictorInfo, fork_worker, torch_threads
from replay.pipeline.output import (
    BackgroundHash,
    ReorderBuffer,
    run_record,
    schema_repairs,
    setup_channels,
)
from replay.pipeline.state import RunState
from replay.pipeline.summary import RunSummary
from replay.pipeline.worker import ProcessRunner
from replay.sinks.mcap_copy import ChunkCopyWriter
from replay.sinks.mcap_out import AugmentedMcapWriter
from replay.sinks.outfile import check_not_input
from replay.sources import LogSource, open_log
from replay.sources.mcap_source import McapSource

__all__ = [  # the run's errors re-exported (see replay.pipeline.checks)
    "AugmentedInputError",
    "FramePlacementError",
    "NothingPredictedError",
    "Progress",
    "run",
]

Progress = Callable[[int, int, int], None]
"""progress(log time done (ns), log duration (ns), messages read)."""


def run(cfg: RunConfig, progress: Progress | None = None) -> RunSummary:
    """Replay one log and write the augmented MCAP.

    Raises:
        ReplayError: bad input (unreadable log, missing role or topic, unknown class,
            existing output, an output that is an input, model load failure); no output
            file is left behind.
    """
    t0 = time.perf_counter()
    check_not_input(cfg.output_path(), cfg.inputs)  # never the recording itself, --force or not
    if cfg.tune_process:  # the caller owns the process (the CLI): see RunConfig.tune_process
        # What is alive now (torch, the typestores, the caller's objects) outlives the run:
        # kept out of the collector's full passes, which would walk it again and again.
        gc.freeze()
        keep_freed_memory()  # big buffers reused, not faulted in again (replay.pipeline.alloc)
    try:
        with open_log(cfg.inputs) as source:
            summary = _run_source(cfg, source, progress, t0)
    finally:
        if cfg.tune_process:
            gc.unfreeze()
    return summary


def _run_source(
    cfg: RunConfig, source: LogSource, progress: Progress | None, t0: float
) -> RunSummary:
    path = ", ".join(str(p) for p in source.paths)
    cfg.check_window(source.time_range_ns(), path)  # --start/--end: before any output
    channels = source.channels()
    refuse_augmented(path, channels)
    roles = find_roles(channels, cfg.roles, path)
    require_roles(roles, channels, path)
    # forked before the run starts threads; it loads the model while the definitions are read
    runner, worker = fork_worker(cfg)
    try:
        decoder = MessageDecoder.for_channels(channels)
        for role_ch in (roles.detections, roles.ego, roles.keypoints, roles.ground_truth):
            if role_ch is not None and not decoder.knows(role_ch):
                raise ReplayError(f"{path}: no definition for {role_ch.msgtype} on {role_ch.topic}")
        schema_repairs(channels, decoder, path)  # refused here, before any output
        place = placement(path, probe_frames(source, roles, decoder))
        if runner is not None:
            state = RunState(cfg, source, runner.info(), roles, runner, worker, place)
        else:
            predictor = model.load_predictor(cfg)
            info = PredictorInfo.of(predictor, cfg.model)
            state = RunState(cfg, source, info, roles, runner, worker, place, predictor)
    except BaseException:
        if runner is not None:
            runner.close()
        raise
    hasher: BackgroundHash | None = None
    in_thread = cfg.tune_process and state.stage.worker == "thread"
    threads = torch_threads(1 if in_thread else None)
    switch = sys.getswitchinterval()
    if in_thread:
        # the forward pass takes the GIL back after every torch op; by default it would
        # wait up to 5 ms each time for the busy main thread to let go of it
        sys.setswitchinterval(SWITCH_S)
    try:
        state.use_fast_decoders(decoder)
        encoder = Encoder(2 if source.profile == "ros2" else 1)
        with _open_writer(cfg, source, decoder) as writer:  # dropped unless finished
            hasher = _start_hash(cfg, source, writer)
            summary = _stream(cfg, source, state, decoder, encoder, writer, progress, t0, hasher)
            check_result(path, state, summary)
            writer.finish()
    except BaseException:
        if hasher is not None:
            hasher.cancel()
        raise
    finally:
        state.stage.close()
        torch_threads(threads)
        sys.setswitchinterval(switch)
    summary.wall_s = time.perf_counter() - t0
    return summary


def _start_hash(
    cfg: RunConfig, source: LogSource, writer: AugmentedMcapWriter | ChunkCopyWriter
) -> BackgroundHash | None:
    """The input's SHA-256, read and hashed in a thread of its own (the chunk reader once
    fed it its chunks; the issue on the house measured that at about 2 %: removed)."""
    if not cfg.hash_input:
        return None
    return BackgroundHash(source.paths)


def _open_writer(
    cfg: RunConfig, source: LogSource, decoder: MessageDecoder
) -> AugmentedMcapWriter | ChunkCopyWriter:
    """The chunk-copying writer when the input allows it, else the record-by-record one.

    Chunks are copied for a single indexed MCAP whose chunks do not overlap, read
    whole (no ``--start``/``--end``), and whose channels all carry their schema (or
    have none the project could fill in).
    """
    whole = cfg.start_s is None and cfg.end_s is None
    if (
        cfg.chunk_copy
        and whole
        and isinstance(source, McapSource)
        and source.chunk_copy_problem() is None
        and all(c.schema_text or not decoder.knows(c) for c in source.channels())
    ):
        schemas, channels = source.summary_records()
        for cid, (name, enc, text) in schema_repairs(
            source.channels(), decoder, str(source.path)
        ).items():
            sid = channels[cid].schema_id  # the copied chunks name the channel, not the schema
            schemas[sid] = Schema(id=sid, data=text, encoding=enc, name=name)
        return ChunkCopyWriter(
            cfg.output_path(),
            source.path,
            source.profile,
            cfg.force,
            schemas,
            channels,
            compression=cfg.compression,
        )
    return AugmentedMcapWriter(
        cfg.output_path(), source.profile, cfg.force, compression=cfg.compression
    )


def _stream(
    cfg: RunConfig,
    source: LogSource,
    state: RunState,
    decoder: MessageDecoder,
    encoder: Encoder,
    writer: AugmentedMcapWriter | ChunkCopyWriter,
    progress: Progress | None,
    t0: float,
    hasher: BackgroundHash | None,
) -> RunSummary:
    silm_ids = setup_channels(writer, source.channels(), decoder, encoder, state.warnings)
    writer.copy_metadata(source.metadata())
    writer.copy_attachments(source.attachments())
    reorder = ReorderBuffer(writer, state.lag_ns)
    emitter = Emitter(state, encoder, reorder, silm_ids, cfg.miss_threshold_m)
    log_start, log_end = source.time_range_ns()
    start_ns, end_ns = cfg.time_window_ns(log_start)
    span_lo = start_ns if start_ns is not None else log_start
    duration = max((end_ns if end_ns is not None else log_end) - span_lo, 1)
    if state.roles.tf_static:
        for raw in source.raw_messages(topics={c.topic for c in state.roles.tf_static}):
            state.handle(raw, decoder)
    role_ids = {
        c.id
        for c in (
            state.roles.detections,
            state.roles.ego,
            state.roles.keypoints,
            state.roles.ground_truth,
        )
        if c is not None
    }
    role_ids |= {c.id for c in (*state.roles.tf_static, *state.roles.tf)}
    loop = Stepper(state, decoder, reorder, emitter, role_ids, span_lo, duration, progress)
    if isinstance(writer, ChunkCopyWriter):
        assert isinstance(source, McapSource)
        loop.chunks(source.chunks(role_ids))
    else:
        out_id = {ch.id: writer.output_channel(ch.id) for ch in source.channels()}
        loop.records(source.raw_messages(start_ns, end_ns), out_id)
    now, n_in = loop.now, loop.n_in
    state.feed(now, flush=True)
    if state.next_pred_ns is not None:
        state.snapshot_until(state.latest_stamp_ns, inclusive=True)
    emitter.emit(state.stage.drain(), final=True)
    reorder.flush(None)
    if progress is not None:
        progress(duration, duration, n_in)
    return _summarise(cfg, source, state, emitter, writer, reorder, n_in, duration, t0, hasher)


def _summarise(
    cfg: RunConfig,
    source: LogSource,
    state: RunState,
    emitter: Emitter,
    writer: AugmentedMcapWriter | ChunkCopyWriter,
    reorder: ReorderBuffer,
    n_in: int,
    duration_ns: int,
    t0: float,
    hasher: BackgroundHash | None,
) -> RunSummary:
    info = state.info
    model_record = {
        "name": info.name,
        "checkpoint_sha256": info.checkpoint_sha256,
        "history_steps": state.T,
        "dt_s": state.dt_s,
        "future_steps": state.F,
        "num_modes": info.num_modes,
        "config": info.config_dict(),
        "prediction_rate_hz": 1e9 / state.period_ns,
    }
    summary = RunSummary(
        inputs=[str(p) for p in source.paths],
        output=str(cfg.output_path()),
        roles=state.roles.describe(),
        role_notes=list(state.roles.notes),
        warnings=list(source.warnings) + state.warnings,
        log_duration_s=duration_ns / 1e9,
        messages_in=n_in,
        messages_out=writer.messages_written + reorder.pending(),
        decode_failures=dict(state.decode_failures),
        first_failure=dict(state.first_failure),
        scenes=state.stage.scenes_predicted,
        empty_scenes=state.empty_scenes,
        batches=state.stage.batches,
        agents_predicted=emitter.agents_predicted,
        agents_scored=emitter.agents_scored,
        scoring=("ground truth " + state.roles.ground_truth.topic)
        if state.roles.ground_truth
        else "tracker smoothed future",
        metrics=emitter.totals.as_dict(),
        model=model_record,
        tracker=state.tracker.stats.as_dict(),
        peak_buffered=reorder.peak,
        keypoints={
            "frames_without": state.assembler.frames_without_keypoints,
            "orphans": state.assembler.orphan_keypoints,
        },
        frames=state.place.as_dict(),
    )
    if isinstance(state.stage.runner, ProcessRunner):
        summary.worker_private_mb = state.stage.runner.private_mb()
    summary.wall_s = time.perf_counter() - t0
    sha = hasher.result() if hasher is not None else ""
    summary.input_sha256 = sha
    writer.add_metadata(
        "silm_replay_run",
        run_record(cfg.as_dict(), model_record, sha, summary.metrics, summary.counts()),
    )
    return summary
