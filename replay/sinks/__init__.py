"""Sinks: where the pipeline's results go (augmented MCAP, Rerun view)."""
