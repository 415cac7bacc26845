"""The networks and their settings: the causal gesture model, the streaming-state base, the config
dataclasses and one-file checkpoints."""
