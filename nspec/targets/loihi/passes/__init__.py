"""Passes of the ``loihi`` target (registered in nspec.passes.PASSES)."""
