"""Diagnostics on the bus: the UDS server of the ECUs on ISO-TP, and UDS clients of it."""
