"""Poses to capture next: safe to run, the board in view, most informative."""
