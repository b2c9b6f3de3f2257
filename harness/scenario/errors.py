"""The error of a scenario that cannot be loaded (below the loader, so that the parts it
checks with, such as the fault checks, raise it without importing the loader)."""

from __future__ import annotations

__all__ = ["ScenarioError"]


class ScenarioError(ValueError):
    """A scenario file is missing, malformed, or has a bad key or value."""
