"""Experiments: sweeps of a spec over overrides, seeds and targets, run on Dask, with resumable results.

    exp = nspec.experiments.load("specs/experiments/channel_neurons.yaml")
    stats = nspec.experiments.run(exp, "results/channel_neurons")
    table = nspec.experiments.summarize("results/channel_neurons")

See docs/experiments.md for the file format and the command line.
"""

from .experiment import LoadedExperiment, Trial, load, loads
from .sweep import plan, run
from .summary import summarize

__all__ = ["LoadedExperiment", "Trial", "load", "loads", "plan", "run", "summarize"]
