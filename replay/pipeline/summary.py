"""What a run did: counts, roles, metrics, timings (the ``--json`` summary)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from replay.json_safe import json_ready


@dataclass
class RunSummary:
    """Summary of one ``replay run``.

    Attributes:
        inputs: the log's paths.
        output: the written MCAP.
        roles: role → ``topic (type)``.
        role_notes: why a channel was chosen where several fitted.
        warnings: e.g. a truncated input read up to the cut.
        log_duration_s: log time covered (s).
        messages_in: input messages read.
        messages_out: messages written (input copies + ``/silm/``).
        decode_failures: topic → messages that failed to decode.
        first_failure: topic → the first failure's message.
        scenes: prediction times predicted.
        empty_scenes: prediction times with no confirmed track (skipped).
        batches: predictor calls.
        agents_predicted: agent predictions over all scenes.
        agents_scored: those with a fully observed future.
        scoring: what the futures were scored against.
        metrics: overall and per-class minADE/minFDE/miss rate (Protocol A, K modes).
        model: name, checkpoint hash, rates.
        tracker: tracker statistics.
        peak_buffered: most messages held in the reorder buffer at once.
        keypoints: keypoint join counts.
        wall_s: wall time (s).
        input_sha256: SHA-256 of the input files.
        frames: the world and ego frames chosen and, per detection frame id, how many
            detections were placed and how (:meth:`Placement.as_dict`).
        problems: what makes the run's figures unreliable (most detections could not
            be placed); the CLI exits 1 when there is any.
        worker_private_mb: the prediction worker process's own memory at the end of the run
            (private pages: what it adds to the run's; None without one, or off Linux).
    """

    inputs: list[str]
    output: str
    roles: dict[str, str | None]
    role_notes: list[str]
    warnings: list[str]
    log_duration_s: float
    messages_in: int
    messages_out: int
    decode_failures: dict[str, int]
    first_failure: dict[str, str]
    scenes: int
    empty_scenes: int
    batches: int
    agents_predicted: int
    agents_scored: int
    scoring: str
    metrics: dict[str, Any]
    model: dict[str, Any]
    tracker: dict[str, Any]
    peak_buffered: int
    keypoints: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    input_sha256: str = ""
    worker_private_mb: float | None = None
    frames: dict[str, Any] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    def counts(self) -> dict[str, Any]:
        """The count fields (for the run metadata record)."""
        return {
            "messages_in": self.messages_in,
            "messages_out": self.messages_out,
            "decode_failures": self.decode_failures,
            "scenes": self.scenes,
            "batches": self.batches,
            "agents_predicted": self.agents_predicted,
            "agents_scored": self.agents_scored,
            "scoring": self.scoring,
        }

    @property
    def messages_per_s(self) -> float:
        """Input messages per wall-clock second."""
        return self.messages_in / self.wall_s if self.wall_s > 0 else float("nan")

    @property
    def realtime_factor(self) -> float:
        """Log duration / wall time."""
        return self.log_duration_s / self.wall_s if self.wall_s > 0 else float("nan")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict (with the derived rates; undefined numbers, e.g. metrics of a run
        that scored nothing, are ``None``)."""
        d = dataclasses.asdict(self)
        d["messages_per_s"] = self.messages_per_s
        d["realtime_factor"] = self.realtime_factor
        out: dict[str, Any] = json_ready(d)
        return out
