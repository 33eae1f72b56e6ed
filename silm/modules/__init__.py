"""SILM modules: subjective intent, local encoder, global encoder, multimodal decoder."""
