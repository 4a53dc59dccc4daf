"""Learned prior: demo datasets and preprocessing, the taxel graph, the paper's GCN models, training and the policy system."""
