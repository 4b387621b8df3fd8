"""Pure-numpy NEF numerics: neuron rate curves, sampling, the hypersphere
projection, least-squares decoders and an on-disk decoder cache."""

from . import cache, dists, neurons, projection, solvers

__all__ = ["cache", "dists", "neurons", "projection", "solvers"]
