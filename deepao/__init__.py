"""DeepAO-GL: neural screen-space ambient occlusion for OpenGL renderers.

The package is split by stage, and data flows one way through it:
``engine`` (scenes, cameras, GL context, G-buffers, ground-truth AO, plugin pass) →
``training`` (datasets, network, training, evaluation) → ``model_export`` (frozen model files).
``glsl`` holds the hand-written shader sources that ship as package data.
"""

__version__ = "0.1.0"
