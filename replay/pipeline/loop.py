"""The per-message part of a run: read, route role messages, step tracker/stage/output.

Two feeds of the same steps: :meth:`Stepper.records` takes messages one by one
and queues each for copying; :meth:`Stepper.chunks` takes whole input chunks
(queued for a byte-for-byte copy) with the log time and channel of each of
their messages, and the payloads of the role channels only. Both step at every
role message and at least every 0.1 s of log time, so the ``/silm/`` output
is the same.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Mapping

from replay.decode.typestore import MessageDecoder
from replay.pipeline.emit import Emitter
from replay.pipeline.output import ReorderBuffer
from replay.pipeline.state import RunState
from replay.sources.base import RawMessage
from replay.sources.mcap_chunks import ChunkCopy, Entry

STEP_NS = 100_000_000
"""Between role messages, the pipeline still steps (and flushes) every 0.1 s of log time."""


class Stepper:
    """Drives one run's stream (see the module doc)."""

    def __init__(
        self,
        state: RunState,
        decoder: MessageDecoder,
        reorder: ReorderBuffer,
        emitter: Emitter,
        role_ids: Collection[int],
        span_lo_ns: int,
        duration_ns: int,
        progress: Callable[[int, int, int], None] | None,
    ) -> None:
        self.state, self.decoder, self.reorder, self.emitter = state, decoder, reorder, emitter
        self.role_ids = frozenset(role_ids)
        self.span_lo, self.duration = span_lo_ns, duration_ns
        self.progress = progress
        self.n_in = 0
        self.now = self.last_step_ns = span_lo_ns

    def step(self, now: int) -> None:
        """Feed the tracker, release scenes, write what the buffer may."""
        state, reorder = self.state, self.reorder
        self.last_step_ns = now
        state.feed(now)
        watermark = reorder.watermark(now)
        released = state.stage.advance(state.latest_stamp_ns, force_log_ns=watermark)
        self.emitter.emit(released, force_log_ns=watermark)
        reorder.flush(watermark)

    def _tick(self, now: int) -> None:
        self.n_in += 1
        if self.progress is not None and self.n_in & 0x3FF == 0:
            self.progress(now - self.span_lo, self.duration, self.n_in)

    def records(self, messages: Iterable[RawMessage], out_id: Mapping[int, int]) -> None:
        """Messages one by one, each queued for copying."""
        reorder, role_ids, state, decoder = self.reorder, self.role_ids, self.state, self.decoder
        for raw in messages:
            now = self.now = raw.log_time_ns
            reorder.push(out_id[raw.channel.id], now, raw.publish_time_ns, raw.data, raw.sequence)
            role = raw.channel.id in role_ids
            if role:
                state.handle(raw, decoder)
            if role or now - self.last_step_ns >= STEP_NS:  # also through other topics
                self.step(now)
            self._tick(now)

    def chunks(self, chunks: Iterable[tuple[ChunkCopy, list[Entry]]]) -> None:
        """Whole input chunks, each queued for a byte-for-byte copy."""
        reorder, state, decoder = self.reorder, self.state, self.decoder
        for chunk, entries in chunks:
            reorder.push_chunk(chunk)
            for now, _, raw in entries:
                self.now = now
                if raw is not None:
                    state.handle(raw, decoder)
                if raw is not None or now - self.last_step_ns >= STEP_NS:
                    self.step(now)
                self._tick(now)
