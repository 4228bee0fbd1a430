"""Baseline conditions (PVP, RLIF, EnsembleDAgger, failure prediction, DAgger, BC) and AGSA's ablations.

Importing the package registers every condition in ``agsa.conditions`` (see ``conditions.py``).
"""

from agsa.baselines import conditions as _conditions  # noqa: F401  (registers the conditions)
