"""The world: everything outside the algorithm (target, obstacles, sensors, flight controllers)."""
