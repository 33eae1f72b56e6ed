"""``replay view``: decode an augmented log into columns and show them in Rerun.

:mod:`replay.view.data` holds the column values, :mod:`replay.view.reader`
builds them from a log, :mod:`replay.view.reference` rebuilds the reference
futures, and :mod:`replay.sinks.rerun_view` logs them (its docstring is the
entity-path convention).
"""
