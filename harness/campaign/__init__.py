"""Campaigns: many runs of scenario variants, one table."""
