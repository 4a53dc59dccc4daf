"""Safety layer: an OSQP model-predictive contact-force filter with per-label limits.

Modules: :mod:`~safety_qp.limits` (limits per label, YAML), :mod:`~safety_qp.kinematics`
(Jacobians of the hand), :mod:`~safety_qp.force_model` (joint command -> predicted contact
force), :mod:`~safety_qp.qp` (the persistent OSQP problem), :mod:`~safety_qp.filter` (one tick on
plain arrays) and :mod:`~safety_qp.system` (the Drake ``SafetyFilter``; import it from there, it
pulls in pydrake's systems framework).
"""

from safety_qp.limits import ClassLimits, LimitsTable, class_key, load_limits  # noqa: F401
