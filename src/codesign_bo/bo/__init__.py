"""The Bayesian optimization engine (paper section "Bayesian Optimization" and "Batch plant design").

It works in the unit cube and maximizes the reward R = -J (Eq. 4); it knows nothing of plants.
"""
