"""Transports: the python-can buses steer-sil runs on, chosen by one bus spec."""
