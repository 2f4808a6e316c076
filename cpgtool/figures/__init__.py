"""Figures (PNG and PDF, fixed style and metadata so that reruns are byte-identical) drawn from
runs, libraries and sweeps. It imports the runs and everything below them."""
