"""Robustness of a current table: Monte Carlo over the declared uncertainty (docs/robustness.md)."""
