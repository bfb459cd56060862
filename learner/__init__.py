"""The learner: training targets, the loss, the training step (pure PyTorch) and the worker loop."""
