"""Frozen-model export: PyTorch weights to the versioned ``.deepao`` file the GLSL runtime reads."""
