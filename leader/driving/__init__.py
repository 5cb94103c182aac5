"""Driving in the crowd: the POMDP model, the planner, observation, the closed loop."""
