"""Replay engines and what they produce (issue 9 moves the engines here)."""
