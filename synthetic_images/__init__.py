"""Synthetic photoelastic scenes with ground truth in photoelastic's output schema."""
