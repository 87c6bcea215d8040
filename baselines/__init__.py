"""Scripted baselines of Rossides et al. 2021 and their evaluation.

``baselines.policies`` holds the controllers (PSO, adapted PSO, original and adapted RPSO,
adapted RPSO with Dynamic Velocity Control), ``baselines.cases`` the evaluated cases of Table 1
(named by rho = c3/(c1 + c2)) and ``make_policy``.
"""
