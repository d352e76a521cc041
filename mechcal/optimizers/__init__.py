"""Optimisers for the weak-subspace optimisation (pluggable; see the subspace stage)."""
