"""Judging a model: motion metrics and the evaluation report on a procedural test split."""
