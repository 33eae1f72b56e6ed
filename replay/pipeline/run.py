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
Either way the output messages are the same.
"""

from __future__ import annotations

import gc
import struct
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from mcap.records import Schema

from replay import ReplayError
from replay.decode.ego import ego_from_odometry
from replay.decode.fast import FAST_DECODERS, same_layout
from replay.decode.ground_truth import GT_DECODERS
from replay.decode.keypoints import keypoints_array
from replay.decode.objects import DETECTION_DECODERS, DecodeContext, UnknownClassError
from replay.decode.placement import FrameProbe, Placement
from replay.decode.probe import probe_frames
from replay.decode.roles import Roles, find_roles, require_roles
from replay.decode.tf import TfTree
from replay.decode.typestore import DecodeError, MessageDecoder
from replay.encode import Encoder
from replay.msgs import ros2_typestore
from replay.pipeline import diagnose, model
from replay.pipeline.alloc import keep_freed_memory
from replay.pipeline.assemble import Assembler
from replay.pipeline.config import RunConfig
from replay.pipeline.emit import Emitter
from replay.pipeline.loop import Stepper
from replay.pipeline.model import SWITCH_S, PredictorInfo, fork_worker, torch_threads
from replay.pipeline.output import (
    SILM_TOPICS,
    BackgroundHash,
    FedFileHash,
    ReorderBuffer,
    run_record,
    schema_repairs,
    setup_channels,
)
from replay.pipeline.stage import PredictionStage, Scene, predictor_fn
from replay.pipeline.summary import RunSummary
from replay.pipeline.truth import GtBuffer
from replay.pipeline.worker import ProcessRunner
from replay.sinks.mcap_copy import ChunkCopyWriter
from replay.sinks.mcap_out import AugmentedMcapWriter
from replay.sinks.outfile import check_not_input
from replay.sources import ChannelInfo, LogSource, RawMessage, open_log
from replay.sources.mcap_source import McapSource
from tracking.config import TrackerConfig
from tracking.tracker import MultiObjectTracker
from tracking.types import EgoPose, class_labels

Progress = Callable[[int, int, int], None]
"""progress(log time done (ns), log duration (ns), messages read)."""


class _Run:
    """State of one run (see module doc)."""

    def __init__(self, cfg: RunConfig, source: LogSource, info: PredictorInfo, roles: Roles,
                 runner: ProcessRunner | None, worker: str, place: Placement,
                 predictor: Any = None) -> None:  # fmt: skip
        """``predictor``: the loaded one, where there is no worker process (``runner``);
        ``place``: the world frame and the TF tree (static transforms read)."""
        self.cfg, self.source, self.roles, self.info = cfg, source, roles, info
        self.place = place
        self.tf_ids = {c.id for c in roles.tf}
        self.tf_static_ids = {c.id for c in roles.tf_static}
        self.ego_chain = set(place.ego_chain)  # frames whose TF moves the ego
        self.T, self.F, self.dt_s = info.history_steps, info.future_steps, info.dt_s
        rate = cfg.rate_hz or 1.0 / self.dt_s
        self.period_ns = round(1e9 / rate)
        self.horizon_ns = round(self.F * self.dt_s * 1e9)
        self.tracker = MultiObjectTracker(TrackerConfig(follow_ids=cfg.follow_ids,
                                                        min_score=cfg.min_score))
        # how far before a prediction time its history reaches (steps + state age + margin)
        self.history_span_ns = round(
            ((self.T - 1) * self.dt_s + self.tracker.config.history_max_age_s + 1.0) * 1e9
        )
        self.asm = Assembler(want_keypoints=roles.keypoints is not None)
        self.gt = GtBuffer(match_m=cfg.gt_match_m) if roles.ground_truth is not None else None
        self.ctx = DecodeContext(topic="", class_map=dict(cfg.class_map),
                                 labels=class_labels(cfg.class_map))  # 2=truck: TRUCK
        max_wait_ns = round(min(cfg.max_wait_s, cfg.batch_size / rate) * 1e9)
        ready_ns = self.horizon_ns + round(cfg.margin_s * 1e9)
        predict, prepare = None, None
        if runner is None:  # else the worker process has the predictor
            from silm.scene import SceneInput

            predict, prepare = predictor_fn(predictor, SceneInput), predictor.prepare
        self.stage = PredictionStage(predict, cfg.batch_size, max_wait_ns, ready_ns,
                                     worker=worker, runner=runner)  # fmt: skip
        self.stage.start(prepare)  # a thread traces (or loads the trace) meanwhile
        # Output is held for: a scene's wait for its batch, its future (horizon + margin),
        # its batch's forward pass in the worker (up to another max wait of log time before
        # the writer must wait for it), and 2 s of slack.
        self.lag_ns = 2 * max_wait_ns + ready_ns + 2_000_000_000
        self.ego: deque[EgoPose] = deque()
        self.next_pred_ns: int | None = None
        self.latest_stamp_ns = -(2**62)
        self.offset_ns = 0  # log time - header stamp of the latest detections message
        self.decode_failures: dict[str, int] = {}
        self.first_failure: dict[str, str] = {}
        self.empty_scenes = 0
        self.gt_unstamped = 0  # ground-truth messages stamped 0 or before: left out
        self.warnings: list[str] = []
        self.fast: dict[int, Callable[[bytes, DecodeContext], Any]] = {}

    # ------------------------------------------------------------------ decode
    def use_fast_decoders(self, decoder: MessageDecoder) -> None:
        """Pick the direct CDR readers for role channels whose layout is the project's."""
        ref = ros2_typestore()
        for role in ("detections", "ground_truth", "keypoints"):
            ch = getattr(self.roles, role)
            fn = FAST_DECODERS.get((role, ch.msgtype)) if ch is not None else None
            if fn is not None and ch.ros_version == 2 and ch.message_encoding == "cdr" \
                    and same_layout(decoder.store(2), ref, ch.msgtype):  # fmt: skip
                self.fast[ch.id] = fn

    def handle(self, raw: RawMessage, decoder: MessageDecoder) -> None:
        """Decode one role message and route it; failures are counted, not fatal."""
        ch, roles = raw.channel, self.roles
        try:
            ctx = DecodeContext(ch.topic, self.ctx.class_map, self.ctx.uuids, self.ctx.labels)
            fast = self.fast.get(ch.id)
            if fast is not None:
                self.route_fast(ch.id, fast(raw.data, ctx), raw.log_time_ns)
                return
            msg = decoder.decode(raw)
            if roles.detections is not None and ch.id == roles.detections.id:
                frame = DETECTION_DECODERS[ch.msgtype](msg, ctx)
                self.offset_ns = raw.log_time_ns - frame.t_ns
                self.asm.add_frame(frame, raw.log_time_ns)
            elif ch.id in self.tf_ids:
                self.add_tf(msg, roles.ego is not None and ch.id == roles.ego.id)
            elif roles.ego is not None and ch.id == roles.ego.id:
                pose = self.place.pose(ego_from_odometry(msg))
                if pose is not None:
                    self.asm.add_pose(pose)
            elif ch.id in self.tf_static_ids:
                self.place.tree.add(msg, static=True)
            elif roles.keypoints is not None and ch.id == roles.keypoints.id:
                self.asm.add_keypoints(keypoints_array(msg))
            elif self.gt is not None and roles.ground_truth is not None:
                self.add_gt(GT_DECODERS[ch.msgtype](msg, ctx))
        except UnknownClassError:
            raise
        except (DecodeError, AttributeError, TypeError, ValueError, IndexError, KeyError,
                struct.error, UnicodeDecodeError) as err:  # fmt: skip
            self.decode_failures[ch.topic] = self.decode_failures.get(ch.topic, 0) + 1
            self.first_failure.setdefault(ch.topic, f"{type(err).__name__}: {err}")

    def add_tf(self, msg: Any, ego: bool) -> None:
        """A dynamic TF message: into the tree; from the ego's channel, the poses it completes."""
        edges = self.place.tree.add(msg)
        if not ego:
            return
        stamps = sorted({t for _, child, t in edges if child in self.ego_chain})
        for t_ns in stamps:
            pose = self.place.tf_pose(t_ns)
            if pose is not None:
                self.asm.add_pose(pose)

    def add_gt(self, frame: Any) -> None:
        """A ground-truth message, placed in the world frame (left out, counted, if not)."""
        if frame.t_ns <= 0:  # an empty or zeroed message: no time to score against
            self.gt_unstamped += 1
            return
        placed = self.place.ground_truth(frame)
        if placed is not None and self.gt is not None:
            self.gt.add(placed)

    def route_fast(self, cid: int, value: Any, log_time_ns: int) -> None:
        """Route a value from a direct reader to its consumer."""
        roles = self.roles
        if roles.detections is not None and cid == roles.detections.id:
            self.offset_ns = log_time_ns - value.t_ns
            self.asm.add_frame(value, log_time_ns)
        elif roles.keypoints is not None and cid == roles.keypoints.id:
            self.asm.add_keypoints(value)
        elif self.gt is not None:
            self.add_gt(value)

    # ------------------------------------------------------------------ track
    def feed(self, now_ns: int, flush: bool = False) -> None:
        """Move ready frames and poses into the tracker, sampling prediction times."""
        poses, frames = self.asm.pop_ready(now_ns, flush)
        for p in poses:
            self.tracker.add_ego_pose(p)
            self.ego.append(p)
        for f in frames:
            self.snapshot_until(f.t_ns)
            self.tracker.update(self.place.frame(f))
            self.latest_stamp_ns = max(self.latest_stamp_ns, f.t_ns)

    def snapshot_until(self, t_frame_ns: int, inclusive: bool = False) -> None:
        """Take the scenes of every prediction time before the frame about to be tracked."""
        if self.next_pred_ns is None:
            first = t_frame_ns + round((self.T - 1) * self.dt_s * 1e9)
            self.next_pred_ns = -(-first // self.period_ns) * self.period_ns
        if t_frame_ns - self.next_pred_ns > 60 * self.period_ns:  # long gap: skip ahead
            self.next_pred_ns = (t_frame_ns // self.period_ns) * self.period_ns
        while self.next_pred_ns < t_frame_ns or (inclusive and self.next_pred_ns == t_frame_ns):
            self.take_scene(self.next_pred_ns)
            self.next_pred_ns += self.period_ns

    def take_scene(self, t_ns: int) -> None:
        """Queue the confirmed tracks' histories at ``t_ns`` as one scene."""
        hist = [h for h in self.tracker.histories(t_ns, self.T, self.dt_s) if h.valid[-1]]
        if not hist:
            self.empty_scenes += 1
            return
        # log time = stamp + the log's offset; a log recorded at log time ~0 with real stamps
        # has a negative offset: its /silm/ messages go at 0 (MCAP times are unsigned)
        log_ns = min(max(t_ns + self.offset_ns, 0), 2**64 - 1)
        ex = self.tracker.existence_probabilities()
        self.stage.add(Scene(t_ns, log_ns, hist, self.ego_at(t_ns),
                             existence={h.track_id: ex.get(h.track_id, 1.0) for h in hist}))

    def ego_at(self, t_ns: int) -> EgoPose | None:
        """The ego pose nearest ``t_ns`` (within 0.5 s), if any."""
        while len(self.ego) > 2 and self.ego[1].t_ns <= t_ns - 5_000_000_000:
            self.ego.popleft()
        best = min(self.ego, key=lambda p: abs(p.t_ns - t_ns), default=None)
        if best is None or abs(best.t_ns - t_ns) > 500_000_000:
            return None
        return best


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
        source = open_log(cfg.inputs)
        try:
            summary = _run_source(cfg, source, progress, t0)
        finally:
            source.close()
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
    _refuse_augmented(path, channels)
    roles = find_roles(channels, cfg.roles, path)
    require_roles(roles, channels, path)
    # forked before the run starts threads; it loads the model while the definitions are read
    runner, worker = fork_worker(cfg)
    try:
        decoder = MessageDecoder.for_channels(channels)
        for role_ch in (roles.detections, roles.ego, roles.keypoints, roles.ground_truth):
            if role_ch is not None and not decoder.knows(role_ch):
                raise ReplayError(
                    f"{path}: no definition for {role_ch.msgtype} on {role_ch.topic}"
                )
        schema_repairs(channels, decoder, path)  # refused here, before any output
        place = _placement(path, probe_frames(source, roles, decoder))
        if runner is not None:
            state = _Run(cfg, source, runner.info(), roles, runner, worker, place)
        else:
            predictor = model.load_predictor(cfg)
            info = PredictorInfo.of(predictor, cfg.model)
            state = _Run(cfg, source, info, roles, runner, worker, place, predictor)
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
        writer = _open_writer(cfg, source, decoder)
        try:
            hasher = _start_hash(cfg, source, writer)
            summary = _stream(cfg, source, state, decoder, encoder, writer, progress, t0,
                              hasher)  # fmt: skip
            _check_result(path, state, summary)
            writer.finish()
        except BaseException:
            writer.abort()
            raise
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


class AugmentedInputError(ReplayError):
    """The input is already an output of ``replay run`` (it has ``/silm/`` channels)."""


def _refuse_augmented(path: str, channels: list[ChannelInfo]) -> None:
    """Refuse an input with ``/silm/`` channels: the output would hold each of them twice.

    Raises:
        AugmentedInputError: a channel's topic is one of the run's own.
    """
    ours = sorted({c.topic for c in channels if c.topic in SILM_TOPICS})
    if ours:
        raise AugmentedInputError(
            f"{path}: already an output of replay run (it has {', '.join(ours)}); run on the "
            "original log, or view this one with replay view")


class NothingPredictedError(ReplayError):
    """The run predicted no agent (the message says why, with the counts); no output."""


def _check_result(path: str, st: _Run, summary: RunSummary) -> None:
    """Fail a run that predicted nothing; warn of each kind of input a run could not use
    and record the problem of one that lost most of it.

    Raises:
        NothingPredictedError: no agent was predicted.
    """
    det = st.roles.detections.topic if st.roles.detections is not None else "detections"
    if summary.agents_predicted == 0:
        why = diagnose.nothing_predicted(summary.tracker, st.place, summary.decode_failures,
                                         det)  # fmt: skip
        notes = "".join(f"; {w}" for w in summary.warnings)  # e.g. a truncated input
        raise NothingPredictedError(f"{path}: no agent was predicted: {why}{notes}")
    summary.warnings += diagnose.unused_input(
        summary.tracker, summary.decode_failures, summary.first_failure, det,
        st.tracker.config.max_detections_per_frame)  # fmt: skip
    if st.roles.keypoints is not None:
        summary.warnings += diagnose.keypoint_losses(
            st.roles.keypoints.topic, st.asm.frames_without_keypoints,
            st.asm.never_matched_keypoints(), st.asm.orphan_keypoints)  # fmt: skip
    gt_topic = st.roles.ground_truth.topic if st.roles.ground_truth is not None else "-"
    if st.gt is not None and st.gt.bad_objects:
        summary.warnings.append(f"{gt_topic}: {st.gt.bad_objects} ground-truth objects without "
                                "a finite, sane position: left out of scoring")
    if st.gt is not None and st.gt.skipped_messages:
        summary.warnings.append(f"{gt_topic}: {st.gt.skipped_messages} ground-truth messages "
                                "repeated a stamp or came after the window had passed it: "
                                "left out")  # fmt: skip
    if st.gt_unstamped:
        summary.warnings.append(f"{gt_topic}: {st.gt_unstamped} ground-truth messages stamped "
                                "0 (empty or zeroed): left out")
    for frame, n in sorted(st.place.gt_unplaced.items()):
        summary.warnings.append(f"{n} ground-truth messages of {gt_topic} in frame "
                                f"{frame!r} left out: TF does not relate it to "
                                f"{st.place.world!r}")  # fmt: skip
    if st.place.tree.bad_transforms:
        topics = ", ".join(c.topic for c in [*st.roles.tf_static, *st.roles.tf]) or "TF"
        summary.warnings.append(f"{topics}: {st.place.tree.bad_transforms} transforms were "
                                "unusable (NaN, no frame name, or a quaternion that is not a "
                                "rotation): skipped")  # fmt: skip
    problem = st.place.problem()
    if problem is not None:
        summary.problems.append(problem)
        summary.warnings.append(problem)


class FramePlacementError(ReplayError):
    """The log's frames cannot be placed in a world frame (no ego pose can be found)."""


def _placement(path: str, probe: FrameProbe) -> Placement:
    """The run's placement of frames, in the world frame the probe chose.

    Raises:
        FramePlacementError: the probe found no world frame (its note says why).
    """
    if probe.world is None:
        raise FramePlacementError(f"{path}: {probe.note}")
    return Placement(TfTree(), probe.world, probe.ego_frame, probe.ego_from_tf,
                     ego_chain=probe.ego_chain)  # fmt: skip


def _start_hash(
    cfg: RunConfig, source: LogSource, writer: AugmentedMcapWriter | ChunkCopyWriter
) -> BackgroundHash | None:
    """The input's hash: fed by the chunk reader when the chunks are copied, else read."""
    if not cfg.hash_input:
        return None
    if isinstance(writer, ChunkCopyWriter) and isinstance(source, McapSource):
        return FedFileHash(source.path)
    return BackgroundHash(source.paths)


def _open_writer(cfg: RunConfig, source: LogSource,
                 decoder: MessageDecoder) -> AugmentedMcapWriter | ChunkCopyWriter:  # fmt: skip
    """The chunk-copying writer when the input allows it, else the record-by-record one.

    Chunks are copied for a single indexed MCAP whose chunks do not overlap, read
    whole (no ``--start``/``--end``), and whose channels all carry their schema (or
    have none the project could fill in).
    """
    whole = cfg.start_s is None and cfg.end_s is None
    if cfg.chunk_copy and whole and isinstance(source, McapSource) \
            and source.chunk_copy_problem() is None \
            and all(c.schema_text or not decoder.knows(c) for c in source.channels()):  # fmt: skip
        schemas, channels = source.summary_records()
        for cid, (name, enc, text) in schema_repairs(source.channels(), decoder,
                                                     str(source.path)).items():  # fmt: skip
            sid = channels[cid].schema_id  # the copied chunks name the channel, not the schema
            schemas[sid] = Schema(id=sid, data=text, encoding=enc, name=name)
        return ChunkCopyWriter(cfg.output_path(), source.path, source.profile, cfg.force,
                               schemas, channels, compression=cfg.compression)  # fmt: skip
    return AugmentedMcapWriter(cfg.output_path(), source.profile, cfg.force,
                               compression=cfg.compression)  # fmt: skip


def _stream(cfg: RunConfig, source: LogSource, st: _Run, decoder: MessageDecoder,
            encoder: Encoder, writer: AugmentedMcapWriter | ChunkCopyWriter,
            progress: Progress | None, t0: float,
            hasher: BackgroundHash | None) -> RunSummary:  # fmt: skip
    silm_ids = setup_channels(writer, source.channels(), decoder, encoder, st.warnings)
    writer.copy_metadata(source.metadata())
    writer.copy_attachments(source.attachments())
    buf = ReorderBuffer(writer, st.lag_ns)
    emitter = Emitter(st, encoder, buf, silm_ids, cfg.miss_threshold_m)
    log_start, log_end = source.time_range_ns()
    start_ns, end_ns = cfg.time_window_ns(log_start)
    span_lo = start_ns if start_ns is not None else log_start
    duration = max((end_ns if end_ns is not None else log_end) - span_lo, 1)
    if st.roles.tf_static:
        for raw in source.raw_messages(topics={c.topic for c in st.roles.tf_static}):
            st.handle(raw, decoder)
    role_ids = {c.id for c in (st.roles.detections, st.roles.ego, st.roles.keypoints,
                               st.roles.ground_truth) if c is not None}  # fmt: skip
    role_ids |= {c.id for c in (*st.roles.tf_static, *st.roles.tf)}
    loop = Stepper(st, decoder, buf, emitter, role_ids, span_lo, duration, progress)
    if isinstance(writer, ChunkCopyWriter):
        assert isinstance(source, McapSource)
        # the input's hash is fed the chunks as the reader reads them (not read twice)
        loop.chunks(source.chunks(role_ids, feed=hasher.feed
                                  if isinstance(hasher, FedFileHash) else None))  # fmt: skip
    else:
        out_id = {ch.id: writer.output_channel(ch.id) for ch in source.channels()}
        loop.records(source.raw_messages(start_ns, end_ns), out_id)
    now, n_in = loop.now, loop.n_in
    st.feed(now, flush=True)
    if st.next_pred_ns is not None:
        st.snapshot_until(st.latest_stamp_ns, inclusive=True)
    emitter.emit(st.stage.drain(), final=True)
    buf.flush(None)
    if progress is not None:
        progress(duration, duration, n_in)
    return _summarise(cfg, source, st, emitter, writer, buf, n_in, duration, t0,
                      hasher)  # fmt: skip


def _summarise(cfg: RunConfig, source: LogSource, st: _Run, emitter: Emitter,
               writer: AugmentedMcapWriter | ChunkCopyWriter, buf: ReorderBuffer,
               n_in: int,
               duration_ns: int, t0: float,
               hasher: BackgroundHash | None) -> RunSummary:  # fmt: skip
    info = st.info
    model_record = {
        "name": info.name, "checkpoint_sha256": info.checkpoint_sha256,
        "history_steps": st.T, "dt_s": st.dt_s, "future_steps": st.F,
        "num_modes": info.num_modes, "config": info.config_dict(),
        "prediction_rate_hz": 1e9 / st.period_ns,
    }  # fmt: skip
    summary = RunSummary(
        inputs=[str(p) for p in source.paths], output=str(cfg.output_path()),
        roles=st.roles.describe(), role_notes=list(st.roles.notes),
        warnings=list(source.warnings) + st.warnings,
        log_duration_s=duration_ns / 1e9, messages_in=n_in,
        messages_out=writer.messages_written + len(buf._heap),
        decode_failures=dict(st.decode_failures), first_failure=dict(st.first_failure),
        scenes=st.stage.scenes_predicted, empty_scenes=st.empty_scenes, batches=st.stage.batches,
        agents_predicted=emitter.agents_predicted, agents_scored=emitter.agents_scored,
        scoring=("ground truth " + st.roles.ground_truth.topic) if st.roles.ground_truth
        else "tracker smoothed future",
        metrics=emitter.totals.as_dict(), model=model_record,
        tracker=st.tracker.stats.as_dict(), peak_buffered=buf.peak,
        keypoints={"frames_without": st.asm.frames_without_keypoints,
                   "orphans": st.asm.orphan_keypoints},
        frames=st.place.as_dict(),
    )  # fmt: skip
    if isinstance(st.stage.runner, ProcessRunner):
        summary.worker_private_mb = st.stage.runner.private_mb()
    summary.wall_s = time.perf_counter() - t0
    sha = hasher.result() if hasher is not None else ""
    summary.input_sha256 = sha
    writer.add_metadata(
        "silm_replay_run",
        run_record(cfg.as_dict(), model_record, sha, summary.metrics, summary.counts()),
    )
    return summary
