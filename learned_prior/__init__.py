"""Learned prior: the taxel graph, the paper's GCN models and the policy system (to come)."""
