"""IS-DESPOT: an online POMDP planner in numba."""
