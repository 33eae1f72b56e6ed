"""The state of one run, and its decode and track steps.

:class:`RunState` is what the stages of :func:`replay.pipeline.run.run` share: the roles
and the world frame chosen before the run, the tracker, the join of the input streams
(:mod:`replay.pipeline.assemble`), the ground truth buffer and the prediction stage. Its
``handle`` decodes one role message and routes it (decode); ``feed`` moves what is ready
into the tracker and samples the prediction times into scenes (track). The stepping of
the stream is :mod:`replay.pipeline.loop`, the scoring and writing
:mod:`replay.pipeline.emit`.
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Callable
from typing import Any

from replay.decode.cdr_readers import FAST_DECODERS, same_layout
from replay.decode.ego import ego_from_odometry
from replay.decode.ground_truth import GT_DECODERS
from replay.decode.keypoints import keypoints_array
from replay.decode.objects import DETECTION_DECODERS, DecodeContext, UnknownClassError
from replay.decode.placement import Placement
from replay.decode.roles import Roles
from replay.decode.typestore import DecodeError, MessageDecoder
from replay.msgs import ros2_typestore
from replay.pipeline.assemble import Assembler
from replay.pipeline.config import RunConfig
from replay.pipeline.model import PredictorInfo
from replay.pipeline.stage import PredictionStage, Scene, predictor_fn
from replay.pipeline.truth import GtBuffer
from replay.pipeline.worker import ProcessRunner
from replay.sources import LogSource, RawMessage
from silm.scene import SceneInput
from tracking.config import TrackerConfig
from tracking.tracker import MultiObjectTracker
from tracking.types import EgoPose, class_labels


class RunState:
    """The state of one run: what the run's stages share, one message at a time (see the
    module doc)."""

    def __init__(
        self,
        cfg: RunConfig,
        source: LogSource,
        info: PredictorInfo,
        roles: Roles,
        runner: ProcessRunner | None,
        worker: str,
        place: Placement,
        predictor: Any = None,
    ) -> None:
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
        self.tracker = MultiObjectTracker(
            TrackerConfig(follow_ids=cfg.follow_ids, min_score=cfg.min_score)
        )
        # how far before a prediction time its history reaches (steps + state age + margin)
        self.history_span_ns = round(
            ((self.T - 1) * self.dt_s + self.tracker.config.history_max_age_s + 1.0) * 1e9
        )
        self.assembler = Assembler(want_keypoints=roles.keypoints is not None)
        self.gt = GtBuffer(match_m=cfg.gt_match_m) if roles.ground_truth is not None else None
        self.ctx = DecodeContext(
            topic="", class_map=dict(cfg.class_map), labels=class_labels(cfg.class_map)
        )  # 2=truck: TRUCK
        max_wait_ns = round(min(cfg.max_wait_s, cfg.batch_size / rate) * 1e9)
        ready_ns = self.horizon_ns + round(cfg.margin_s * 1e9)
        predict, prepare = None, None
        if runner is None:  # else the worker process has the predictor
            predict, prepare = predictor_fn(predictor, SceneInput), predictor.prepare
        self.stage = PredictionStage(
            predict, cfg.batch_size, max_wait_ns, ready_ns, worker=worker, runner=runner
        )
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
            if (
                fn is not None
                and ch.ros_version == 2
                and ch.message_encoding == "cdr"
                and same_layout(decoder.store(2), ref, ch.msgtype)
            ):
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
                self.assembler.add_frame(frame, raw.log_time_ns)
            elif ch.id in self.tf_ids:
                self.add_tf(msg, roles.ego is not None and ch.id == roles.ego.id)
            elif roles.ego is not None and ch.id == roles.ego.id:
                pose = self.place.pose(ego_from_odometry(msg))
                if pose is not None:
                    self.assembler.add_pose(pose)
            elif ch.id in self.tf_static_ids:
                self.place.tree.add(msg, static=True)
            elif roles.keypoints is not None and ch.id == roles.keypoints.id:
                self.assembler.add_keypoints(keypoints_array(msg))
            elif self.gt is not None and roles.ground_truth is not None:
                self.add_gt(GT_DECODERS[ch.msgtype](msg, ctx))
        except UnknownClassError:
            raise
        except (
            DecodeError,
            AttributeError,
            TypeError,
            ValueError,
            IndexError,
            KeyError,
            struct.error,
            UnicodeDecodeError,
        ) as err:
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
                self.assembler.add_pose(pose)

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
            self.assembler.add_frame(value, log_time_ns)
        elif roles.keypoints is not None and cid == roles.keypoints.id:
            self.assembler.add_keypoints(value)
        elif self.gt is not None:
            self.add_gt(value)

    # ------------------------------------------------------------------ track
    def feed(self, now_ns: int, flush: bool = False) -> None:
        """Move ready frames and poses into the tracker, sampling prediction times."""
        poses, frames = self.assembler.pop_ready(now_ns, flush)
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
        self.stage.add(
            Scene(
                t_ns,
                log_ns,
                hist,
                self.ego_at(t_ns),
                existence={h.track_id: ex.get(h.track_id, 1.0) for h in hist},
            )
        )

    def ego_at(self, t_ns: int) -> EgoPose | None:
        """The ego pose nearest ``t_ns`` (within 0.5 s), if any."""
        while len(self.ego) > 2 and self.ego[1].t_ns <= t_ns - 5_000_000_000:
            self.ego.popleft()
        best = min(self.ego, key=lambda p: abs(p.t_ns - t_ns), default=None)
        if best is None or abs(best.t_ns - t_ns) > 500_000_000:
            return None
        return best
