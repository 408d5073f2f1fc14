"""Whole-pipeline tests across layers: faults, real time, bad input everywhere."""
