"""Geometry, cameras and trajectories: the maths every stage shares.

No file I/O; imports only ``vcrn.core`` (and the package's base modules)."""
