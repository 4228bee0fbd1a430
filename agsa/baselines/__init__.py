"""Baselines (PVP, RLIF, EnsembleDAgger, failure prediction, DAgger, BC): their gates and learners,
and in ``factories.py`` the factories the registry (agsa/conditions.py) builds conditions from.
"""
