"""Safety layer: an OSQP model-predictive contact-force filter with per-label limits."""
