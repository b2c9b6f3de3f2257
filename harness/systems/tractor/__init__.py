"""The ``tractor`` system: the electro-hydraulic steering of a tractor (paper 002)."""
