"""Sinks: the augmented MCAP writers and the rules of where an output file may go."""
