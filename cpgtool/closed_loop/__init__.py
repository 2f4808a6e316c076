"""Closed loop: a run driven through the physics plant (cpgtool.plant) and judged; the arm's
here, a robot kind's own through its ``closed_loop`` hook (the walker's:
:mod:`cpgtool.walking.closed_loop`)."""
