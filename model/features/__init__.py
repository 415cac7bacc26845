"""What the networks read and write: audio I/O, loudness, word timings, causal speech features and the
pose feature layout with its decoding; and the face read from the same audio: visemes, blinks and gaze."""
