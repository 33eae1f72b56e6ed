"""Replay room: log sources, message decoding/encoding, the pipeline, sinks, scoring, CLI.

Imported by nobody inside the project.
"""

__version__ = "0.1.0"


class ReplayError(Exception):
    """Root of the errors raised by the replay room; the CLI turns it into an exit code."""
