"""Evaluation: the metrics, their streaming summary, offline evaluation, conflicts and their scores, and realism."""
