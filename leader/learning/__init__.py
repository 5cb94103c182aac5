"""LEADER's learning: the attention generator, the critic, and the minimax training loop."""
