"""The ``eps`` system: the passenger-car electric power steering (paper 000)."""
