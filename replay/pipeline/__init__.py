"""The replay pipeline: the only place where the three rooms meet.

``from replay.pipeline.run import run`` with a :class:`replay.pipeline.config.RunConfig`.
This package's ``__init__`` imports nothing, so its value modules
(:mod:`replay.pipeline.scores`) can be used by the encoders without a cycle.
"""
