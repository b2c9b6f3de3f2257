"""The nodes on the bus: plant, ECU and recorder, their clocks and the lockstep protocol."""
