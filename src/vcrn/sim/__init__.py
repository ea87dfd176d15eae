"""Virtual subsea scene simulator: scene, rendering, water, trajectories and mission output."""
