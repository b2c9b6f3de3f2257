"""XCP on CAN for the ECUs: the CAN binding of the slave, the A2L file of its memory."""
