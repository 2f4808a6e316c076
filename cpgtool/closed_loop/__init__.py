"""Closed loop: a run driven through the physics plant (cpgtool.plant) and judged."""
