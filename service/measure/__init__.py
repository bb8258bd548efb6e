"""Traces as arrays: the in-memory side of measuring runs (preprocessing and metrics)."""
