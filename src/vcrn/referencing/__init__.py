"""Referencing: registering the current stereo pair to a stored reference point (PR1 / PR2)."""
