"""Evaluation on the standard benchmarks: runs, scoring, tables."""
