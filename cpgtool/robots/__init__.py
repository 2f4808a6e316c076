"""Robots: the shipped URDFs and their metadata, pinocchio kinematics (the source of truth for
kinematics and dynamics) and the planar biped's model. It imports only :mod:`cpgtool.core`."""
