"""Training side of DeepAO-GL: dataset builder, network, training and evaluation (needs torch)."""
