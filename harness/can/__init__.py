"""The bus layer: CAN matrices, the codec compiled from them, E2E protection, bus load."""
