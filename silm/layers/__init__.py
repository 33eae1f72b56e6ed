"""Reusable blocks: MLPs, masked attention, Transformer blocks."""
