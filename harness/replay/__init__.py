"""Replays: a log onto a bus, a recording into a fresh ECU or plant, compared."""
