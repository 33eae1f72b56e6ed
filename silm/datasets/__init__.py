"""Dataset adapters producing :class:`silm.features.SceneArrays` windows."""
