"""Slots of the world's small state vectors: the ego and the counters.

One definition for every reader: the world (:mod:`sim2d.world`), the motion
kernels (:mod:`sim2d.motion`), the crowd manager (:mod:`sim2d.crowd`) and the
planner's driving model (``leader.driving.model``).

The ego vector (float64) starts with the ``EGO_MOTION_DIM`` slots the motion
kernels read and write: position x, y [m], heading [rad], speed [m/s],
progress along the reference path [m] and the last steering angle [rad].
The world's ego adds its box, length and width [m] (``EGO_DIM`` slots in
all); the planner's model keeps only the motion slots in its state row (the
box is in its data).

The counters (int64, ``NUM_COUNTERS``): steps done, the next agent id, the
ego-exo collisions so far (agent-steps in contact), and the agents in
contact during the last step.
"""

EGO_X, EGO_Y, EGO_HEADING, EGO_SPEED, EGO_PROGRESS, EGO_STEER = range(6)
EGO_MOTION_DIM = 6
"""Slots the motion kernels own, at the start of every ego vector."""
EGO_LENGTH, EGO_WIDTH = EGO_MOTION_DIM, EGO_MOTION_DIM + 1
EGO_DIM = EGO_MOTION_DIM + 2
"""Slots of the world's ego vector."""

C_STEP, C_NEXT_ID, C_COLLISIONS, C_HITS_NOW = range(4)
NUM_COUNTERS = 4
