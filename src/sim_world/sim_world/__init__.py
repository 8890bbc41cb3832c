"""Lockstep simulator of the UAV formation and fault injection."""
