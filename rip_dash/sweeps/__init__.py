"""Sweeps of many closed-loop runs: the engine, its kernel, Dask, and the robustness, ROA and Q studies."""
