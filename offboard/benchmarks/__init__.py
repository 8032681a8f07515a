"""Benchmarks: scripts that print figures (``offboard bench NAME``). Not tests."""
