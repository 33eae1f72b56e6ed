"""The run's checks of its input and its result: refused inputs, the frames, nothing predicted.

Before the stream, :func:`refuse_augmented` refuses an input that is already an output and
:func:`placement` a log whose frames have no world frame; after it, :func:`check_result`
fails a run that predicted nothing and warns of each kind of input it could not use.
"""

from __future__ import annotations

from replay import ReplayError
from replay.decode.frame_probe import FrameProbe
from replay.decode.placement import Placement
from replay.decode.tf import TfTree
from replay.pipeline import diagnose
from replay.pipeline.output import SILM_TOPICS
from replay.pipeline.state import RunState
from replay.pipeline.summary import RunSummary
from replay.sources import ChannelInfo


class AugmentedInputError(ReplayError):
    """The input is already an output of ``replay run`` (it has ``/silm/`` channels)."""


def refuse_augmented(path: str, channels: list[ChannelInfo]) -> None:
    """Refuse an input with ``/silm/`` channels: the output would hold each of them twice.

    Raises:
        AugmentedInputError: a channel's topic is one of the run's own.
    """
    ours = sorted({c.topic for c in channels if c.topic in SILM_TOPICS})
    if ours:
        raise AugmentedInputError(
            f"{path}: already an output of replay run (it has {', '.join(ours)}); run on the "
            "original log, or view this one with replay view"
        )


class NothingPredictedError(ReplayError):
    """The run predicted no agent (the message says why, with the counts); no output."""


def check_result(path: str, state: RunState, summary: RunSummary) -> None:
    """Fail a run that predicted nothing; warn of each kind of input a run could not use
    and record the problem of one that lost most of it.

    Raises:
        NothingPredictedError: no agent was predicted.
    """
    det = state.roles.detections.topic if state.roles.detections is not None else "detections"
    if summary.agents_predicted == 0:
        why = diagnose.nothing_predicted(summary.tracker, state.place, summary.decode_failures, det)
        notes = "".join(f"; {w}" for w in summary.warnings)  # e.g. a truncated input
        raise NothingPredictedError(f"{path}: no agent was predicted: {why}{notes}")
    summary.warnings += diagnose.unused_input(
        summary.tracker,
        summary.decode_failures,
        summary.first_failure,
        det,
        state.tracker.config.max_detections_per_frame,
    )
    if state.roles.keypoints is not None:
        joined = state.assembler
        summary.warnings += diagnose.keypoint_losses(
            state.roles.keypoints.topic,
            joined.frames_without_keypoints,
            joined.never_matched_keypoints(),
            joined.orphan_keypoints,
        )
    gt_topic = state.roles.ground_truth.topic if state.roles.ground_truth is not None else "-"
    if state.gt is not None and state.gt.bad_objects:
        summary.warnings.append(
            f"{gt_topic}: {state.gt.bad_objects} ground-truth objects without "
            "a finite, sane position: left out of scoring"
        )
    if state.gt is not None and state.gt.skipped_messages:
        summary.warnings.append(
            f"{gt_topic}: {state.gt.skipped_messages} ground-truth messages "
            "repeated a stamp or came after the window had passed it: "
            "left out"
        )
    if state.gt_unstamped:
        summary.warnings.append(
            f"{gt_topic}: {state.gt_unstamped} ground-truth messages stamped "
            "0 (empty or zeroed): left out"
        )
    for frame, n in sorted(state.place.gt_unplaced.items()):
        summary.warnings.append(
            f"{n} ground-truth messages of {gt_topic} in frame "
            f"{frame!r} left out: TF does not relate it to "
            f"{state.place.world!r}"
        )
    if state.place.tree.bad_transforms:
        topics = ", ".join(c.topic for c in [*state.roles.tf_static, *state.roles.tf]) or "TF"
        summary.warnings.append(
            f"{topics}: {state.place.tree.bad_transforms} transforms were "
            "unusable (NaN, no frame name, or a quaternion that is not a "
            "rotation): skipped"
        )
    problem = state.place.problem()
    if problem is not None:
        summary.problems.append(problem)
        summary.warnings.append(problem)


class FramePlacementError(ReplayError):
    """The log's frames cannot be placed in a world frame (no ego pose can be found)."""


def placement(path: str, probe: FrameProbe) -> Placement:
    """The run's placement of frames, in the world frame the probe chose.

    Raises:
        FramePlacementError: the probe found no world frame (its note says why).
    """
    if probe.world is None:
        raise FramePlacementError(f"{path}: {probe.note}")
    return Placement(
        TfTree(), probe.world, probe.ego_frame, probe.ego_from_tf, ego_chain=probe.ego_chain
    )
