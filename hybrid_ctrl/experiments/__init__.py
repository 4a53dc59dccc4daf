"""Experiments over many episodes: evaluation (success rates per object) and tuning the safety
limits. Built on the hybrid_ctrl core (scenario, diagram, episode, parallel backends)."""
