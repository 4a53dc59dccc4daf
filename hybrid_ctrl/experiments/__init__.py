"""Experiments over many episodes: evaluation (success rates per object), tuning the safety
limits, and the paper's Section V (``hybrid-ctrl experiment NAME``, :data:`EXPERIMENTS`) with
its report (:mod:`hybrid_ctrl.experiments.report`). Built on the hybrid_ctrl core (scenario,
diagram, episode, parallel backends)."""

# name -> module of an experiment of ``hybrid-ctrl experiment`` (the contract: experiments.base),
# in the report's order
EXPERIMENTS = {
    "models": "hybrid_ctrl.experiments.models",
    "labels": "hybrid_ctrl.experiments.labels",
    "features": "hybrid_ctrl.experiments.features",
    "disturbance": "hybrid_ctrl.experiments.disturbance",
    "untrained": "hybrid_ctrl.experiments.untrained",
    "safety": "hybrid_ctrl.experiments.safety",
}
