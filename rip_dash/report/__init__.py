"""The HTML report: one self-contained file of the current inputs, their results and sweeps."""
