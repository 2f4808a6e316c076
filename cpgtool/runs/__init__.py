"""Runs of a schedule: parsing schedules, simulating and writing a run, validating a schedule
against its library, parameter sweeps, the AS/AOS comparison and the biped's walking view of a
run (contacts, ZMP). Figures and reports sit above this layer."""
