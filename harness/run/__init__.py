"""A run: the launcher, the analysis of its folder, the summary and the report."""
