"""The live pipeline: audio sources and devices, the streaming and batched generators, the frame loop,
session building, avatars and recording."""
