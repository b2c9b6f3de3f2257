"""Faults: the kinds, their injection on the bus and in logs, and their judgement."""
