"""The replay pipeline: the only place where the three rooms meet.

``from replay.pipeline.run import run`` with a :class:`replay.pipeline.config.RunConfig`.
This package's ``__init__`` imports nothing, so importing one of its modules
does not import the others.
"""
