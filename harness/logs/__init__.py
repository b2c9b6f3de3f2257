"""CAN logs: reading any python-can format, selecting, inspecting, cutting, converting."""
