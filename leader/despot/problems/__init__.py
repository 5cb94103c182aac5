"""Benchmark problems for the planner."""
