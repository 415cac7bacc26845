"""Learning from data: the prepared-data format, data preparation, the losses and the training loop."""
