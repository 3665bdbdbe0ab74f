"""Exact amplification gradients per slot (:mod:`~patopt.robustness.gradients`): how
sensitive a pattern's worst blade is to each slot's deviation (adjoint of the forced
response), used by the worst-case objective, the free-form polish and ``patopt
sensitivity``."""
