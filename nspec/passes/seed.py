"""Seeding: give every ensemble its own seed.

Requires: lowered graph. Ensures: every Ensemble has ``seed`` set. A seed
given in the spec is kept; otherwise it derives from the graph seed and the
ensemble's own name, so adding or removing another object never changes it.
"""

from __future__ import annotations

import dataclasses
import hashlib

from ..ir import Ensemble, Graph


def derive(seed: int, name: str) -> int:
    digest = hashlib.sha256(f"{seed}/{name}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def run(graph: Graph, ctx) -> Graph:
    ops = [dataclasses.replace(o, seed=derive(graph.seed, o.name)) if isinstance(o, Ensemble) and o.seed is None
           else o for o in graph.ops]
    return graph.replace_ops(ops)
