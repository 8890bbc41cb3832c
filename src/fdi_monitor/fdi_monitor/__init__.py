"""Fault detection and isolation monitor for the UAV formation."""
