"""The human-facing report: figures (PNG) and one HTML page beside report.json."""
