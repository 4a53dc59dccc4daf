"""Demonstrations: collecting them with the scripted demonstrator, importing real recordings,
plotting a trial. Built on the hybrid_ctrl core (scenario, diagram, episode)."""
