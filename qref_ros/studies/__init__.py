"""Offline studies: the paper's cases and figures, sweeps, the worst-case search, executors."""
