"""Specs built from Python: a thin layer over the dict form of :func:`nspec.loads`.

Each call adds one object to a plain dict with the same keys a YAML file has and
remembers the Python line it came from; :meth:`Builder.build` checks the dict
exactly as a file is checked, and a problem in an object is reported at the
line of the call that made it (``notebook.py:12:5: NS114 ... [ensembles.a.n_neurons]``).

    b = Builder("osc", dt=0.001, seed=0)
    a = b.ensemble("a", n_neurons=100, dimensions=1)
    u = b.input("u", function="sin(2 * pi * t)")
    b.connect(u, a, synapse=0.005)
    b.probe("a_out", a, synapse=0.01)
    spec = b.build()   # a LoadedSpec, as nspec.load gives for a file

The keyword arguments are the spec's own keys (``from`` is the first argument of
:meth:`connect`); objects are referred to by name, so ``"a[0:2]"`` selects a slice.
"""

from __future__ import annotations

import os

from .diagnostics import Collector, NSpecError, SourceLoc
from .schema import Limits, LoadedSpec, call_site, check, loaded_dict, site_sources


class Builder:
    """Collects the objects of one spec; ``top`` are its top-level keys (``params``, ``targets``, ...)."""

    def __init__(self, name: str, *, dt: float = 0.001, seed: int = 0, **top):
        self.data: dict = {"nspec": 1, "name": name, "dt": dt, "seed": seed, **top}
        self.sites: dict[tuple, SourceLoc | None] = {(): call_site()}
        self._early = Collector()  # problems a dict cannot hold (a name given twice), reported by build()

    def _add(self, section: str, name: str, fields: dict) -> str:
        objects = self.data.setdefault(section, {})
        here = call_site()
        if isinstance(objects, dict) and name in objects:
            first = self.sites.get((section, name))
            self._early.add("NS103", f"duplicate key '{name}'", here, f"{section}.{name}",
                            [f"the first one is at {first}" if first else None])
            return name
        if isinstance(objects, dict):
            objects[name] = fields
            self.sites[(section, name)] = here
        return name

    def ensemble(self, name: str, **fields) -> str:
        return self._add("ensembles", name, fields)

    def input(self, name: str, **fields) -> str:
        """An input: ``value=``, ``function=`` or ``host=``."""
        return self._add("inputs", name, fields)

    def node(self, name: str, **fields) -> str:
        return self._add("nodes", name, fields)

    def output(self, name: str, **fields) -> str:
        return self._add("outputs", name, fields)

    def layers(self, name: str, **fields) -> str:
        """A layer stack: ``input=``, ``stack=[{"type": "dense", "units": 10}, ...]``, ..."""
        return self._add("layers", name, fields)

    def probe(self, name: str, of: str, **fields) -> str:
        return self._add("probes", name, {"of": of, **fields})

    def connect(self, pre: str, post: str, **fields) -> int:
        """A connection from ``pre`` to ``post``; returns its index in ``connections``."""
        connections = self.data.setdefault("connections", [])
        if not isinstance(connections, list):
            connections = self.data["connections"] = []
        connections.append({"from": pre, "to": post, **fields})
        self.sites[("connections", len(connections) - 1)] = call_site()
        return len(connections) - 1

    def robot(self, **fields) -> None:
        self.data["robot"] = fields
        self.sites[("robot",)] = call_site()

    def build(self, path: str | os.PathLike | None = None, root: str | os.PathLike | None = None,
              budget=None, limits: Limits = Limits()) -> LoadedSpec:
        """The checked spec; raises :class:`nspec.NSpecError` with every problem. ``path`` names it
        and anchors the files it names (default ``<builder>``, relative to the working folder)."""
        loaded = loaded_dict(self.data, os.fspath(path) if path is not None else "<builder>", self.sites, limits)
        if root is not None:
            loaded.root = os.path.abspath(root)
        result, diags = check(loaded, budget)
        diags = self._early.diagnostics + diags
        if result is None or self._early.has_errors:
            raise NSpecError(diags, site_sources(diags))
        return result


__all__ = ["Builder"]
