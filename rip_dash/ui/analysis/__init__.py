"""The analysis tabs (Robustness, Region of attraction, Q landscape) and their background sweeps."""
