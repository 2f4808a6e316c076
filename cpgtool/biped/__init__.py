"""The seven-link planar biped: model, zero moment point, inverse dynamics and gait design."""
