"""Drive logs (format v1 and adapters), the replay engine and its outputs."""
