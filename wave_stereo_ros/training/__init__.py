"""Training pipeline: synthetic data, augmentation, loss and the DDP-capable training loop."""
