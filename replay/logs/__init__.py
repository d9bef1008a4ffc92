"""Drive logs: the format, reading, writing, validation and derived logs."""
