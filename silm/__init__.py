"""SILM room: features, the network, losses, metrics, datasets, training, checkpoints.

Imports torch, numpy and only the plain types of ``tracking``.
"""


class SILMError(Exception):
    """Root of the errors raised by the SILM room."""
