"""Scenarios: the TOML description of a run, its loader and its key reference."""
