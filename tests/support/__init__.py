"""Helpers shared by the tests (processes on loopback, free ports)."""
