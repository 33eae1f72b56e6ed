"""Where a view goes: an ``.rrd`` recording or a Rerun viewer (spawned or connected)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from replay import ReplayError
from replay.sinks.outfile import remove_stale_temps, temp_path
from replay.view.data import ViewData
from replay.view.rerun_log import ViewConfig, ViewStats, log_view


class ViewError(ReplayError):
    """The view could not be written or sent."""


def blueprint() -> rrb.Blueprint:
    """The layout ``replay view`` opens with: the 3D scene beside the metric plots."""
    plots = [
        rrb.TimeSeriesView(origin=f"metrics/{name}", name=name)
        for name in ("min_ade_m", "min_fde_m", "miss_rate")
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="scene (map)"),
            rrb.Vertical(*plots, rrb.TimeSeriesView(origin="metrics/agents", name="per agent")),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def write_rrd(data: ViewData, path: Path, config: ViewConfig | None = None) -> ViewStats:
    """Write ``data`` as an ``.rrd`` recording (with the blueprint) without a viewer.

    The recording is written under a temporary name beside ``path`` and renamed when
    complete: a failure leaves no partial file, and ``path`` is replaced only then.

    Raises:
        ViewError: the file could not be written.
    """
    cfg = config or ViewConfig()
    remove_stale_temps(path)
    tmp = temp_path(path)  # renamed to ``path`` once complete; an existing one is untouched
    rec = rr.RecordingStream(cfg.application_id, recording_id=_recording_id(data))
    try:
        try:
            rec.save(tmp, default_blueprint=blueprint())
            stats = log_view(data, rec, cfg)
            rec.flush()
        finally:
            rec.disconnect()
        os.replace(tmp, path)
    except (OSError, RuntimeError, ValueError) as err:
        tmp.unlink(missing_ok=True)
        raise ViewError(f"{path}: could not write the recording: {err}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return stats


def send_to_viewer(
    data: ViewData, *, spawn: bool, url: str | None = None, config: ViewConfig | None = None
) -> ViewStats:
    """Spawn a viewer (``spawn``) or connect to a running one at ``url``, and send ``data``.

    Args:
        data: Decoded log.
        spawn: Start a viewer process (``rr.spawn``); else connect.
        url: gRPC URL of a running viewer; None for Rerun's default.
        config: Drawing options.

    Raises:
        ViewError: no viewer could be spawned or reached.
    """
    cfg = config or ViewConfig()
    rec = rr.RecordingStream(cfg.application_id, recording_id=_recording_id(data))
    try:
        if spawn:
            rec.spawn(default_blueprint=blueprint())
        else:
            rec.connect_grpc(url, default_blueprint=blueprint())
        stats = log_view(data, rec, cfg)
        rec.flush(timeout_sec=cfg.send_timeout_s)  # raises when the viewer is unreachable
    except (OSError, RuntimeError) as err:
        rec.disconnect()
        raise ViewError(f"Could not reach a Rerun viewer: {err}") from None
    return stats


def _recording_id(data: ViewData) -> str:
    """Stable id: the same log gives the same recording (the viewer merges re-sends)."""
    digest = hashlib.sha1(data.source_path.encode()).hexdigest()[:12]
    return f"{Path(data.source_path).name or 'log'}-{digest}"
