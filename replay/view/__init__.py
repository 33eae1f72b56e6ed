"""``replay view``: decode an augmented log into columns and show them in Rerun.

Reading: :mod:`replay.view.reader` finds the channels and reads the log once,
:mod:`replay.view.records` keeps a compact record of each message,
:mod:`replay.view.columns` turns the records into the columns of
:mod:`replay.view.data`, :mod:`replay.view.tf_ego` places an ego known only from TF,
:mod:`replay.view.reference` rebuilds the reference futures, and
:mod:`replay.view.usable` says why a log has nothing to show.

Showing: :mod:`replay.view.rerun_log` logs the columns to Rerun (its docstring is
the entity-path convention), :mod:`replay.view.rerun_out` sends them to an
``.rrd`` file or a viewer, and :mod:`replay.view.rrd` reads a recording back.
"""
