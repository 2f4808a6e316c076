"""Robots: the shipped URDFs and their metadata, pinocchio kinematics (the source of truth for
kinematics and dynamics). The planar biped's model is walking's (:mod:`cpgtool.walking.model`).
It imports only :mod:`cpgtool.core`."""
