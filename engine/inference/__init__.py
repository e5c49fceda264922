"""Neural AO inference without PyTorch: a numpy reference over the frozen graph and the
generated-GLSL runtimes (compute and fragment)."""
