"""Reports composed from runs and figures: ``report`` (figures and tables of a written run),
``reproduce`` (the paper's experiments end to end) and ``demo``."""
