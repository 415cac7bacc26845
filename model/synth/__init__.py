"""The procedural co-speech corpus: espeak-ng speech, rule-based motion timed to it, and the style axes
that parameterise it."""
