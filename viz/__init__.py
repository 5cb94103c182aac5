"""Browser view (viser) of the simulator, the belief and the attention."""
