"""Loading a spec to train its layer stacks: a weights file it names may not exist yet.

``nspec train`` writes the weights file a stack names; before the first training
there is none, so the NS210 (missing file) of a stack's ``weights`` is not an
error here: that stack starts from nspec's seeded Glorot weights (nspec/lower.py).
Any other error is raised as usual.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from pathlib import Path

from ..diagnostics import NSpecError
from . import LoadedSpec, check
from .loader import load_file


def _get(data: dict, dotted: str):
    """The value at a dotted path such as ``layers.vision.weights``, or None."""
    for part in dotted.split("."):
        data = data.get(part) if isinstance(data, dict) else None
    return data


def load_for_training(spec, fresh: bool = False, root=None) -> tuple[LoadedSpec, dict[str, str]]:
    """(the checked spec, {stack: the weights file it names} for the stacks that start from Glorot).

    ``spec``: a path or a LoadedSpec. A weights file that does not exist yet is no error
    here (training writes it); with ``fresh`` every stack's weights are dropped."""

    if isinstance(spec, LoadedSpec) and not fresh:
        return spec, {}
    loaded = spec.source if isinstance(spec, LoadedSpec) else load_file(spec, root=root)
    loaded = dataclasses.replace(loaded, data=copy.deepcopy(loaded.data))
    result, diags = check(loaded)
    dropped: dict[str, str] = {}
    base = Path(loaded.file).parent
    missing = [d for d in diags if d.is_error and d.code == "NS210" and (d.path or "").endswith(".weights")
               and not os.path.lexists(base / str(_get(loaded.data, d.path)))]
    if result is None and len(missing) == len([d for d in diags if d.is_error]) or fresh:
        for name, stack in (loaded.data.get("layers") or {}).items():
            if isinstance(stack, dict) and "weights" in stack:
                if fresh or any(d.path == f"layers.{name}.weights" for d in missing):
                    dropped[name] = stack.pop("weights")
        result, diags = check(loaded)
    if result is None:
        raise NSpecError(diags, {loaded.file: loaded.text})
    return result, dropped
