"""Rendered capture sets with known truth, and the 3-D error against that truth."""
