"""Judging a model on a procedural test split: evaluate.py runs the sections (split, style_fidelity, timing,
diversity, stability, style_projection, real_speech) on statistics from metrics.py, checks them against
targets.py, and report.py and plots.py write the result."""
