"""Runtime side of DeepAO-GL: GL context, scenes, cameras, G-buffers, ground truth, AO passes.

Nothing in ``deepao.engine`` imports PyTorch.
"""
