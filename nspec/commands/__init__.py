"""Commands of the ``nspec`` CLI that belong to one feature: each module parses its
arguments, calls that feature's Python API and prints. This is the CLI layer
(with :mod:`nspec.cli`): nothing below it imports it.

- :mod:`.experiments`: ``nspec sweep`` and ``nspec summarize`` (nspec.experiments)
- :mod:`.train`: ``nspec train`` (nspec.targets.torch.train)
- :mod:`.robot`: closed-loop ``nspec run`` and ``nspec dataset`` (nspec.robots)
"""
