"""Runtime side of DeepAO-GL: GL context, scenes, cameras, G-buffers, ground truth, AO passes.

Nothing in ``deepao.engine`` needs PyTorch: only the optional torch inference backend and the
torch rows of ``deepao bench inference`` import it, lazily, when it is installed.
"""
