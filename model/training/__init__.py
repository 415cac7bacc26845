"""Learning from data: the prepared-data format, data preparation, the losses, the training loop and
offline generation."""
