"""Guided labs: TOML lab files, their answer expressions, results tables and grading (no UI)."""
