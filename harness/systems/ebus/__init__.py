"""The ``ebus`` system: the steering drive of an electric bus (paper 001)."""
