"""Seeding: give every ensemble and every noise input its own seed.

Requires: lowered graph. Ensures: every Ensemble and every noise Source has
``seed`` set. A seed given in the spec is kept; otherwise it derives from the
graph seed and the object's own name, so adding or removing another object
never changes it.
"""

from __future__ import annotations

import dataclasses
import hashlib

from ..ir import Ensemble, Graph, Source
from ..noise import KINDS


def derive(seed: int, name: str) -> int:
    digest = hashlib.sha256(f"{seed}/{name}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def run(graph: Graph, ctx) -> Graph:
    ops = [dataclasses.replace(o, seed=derive(graph.seed, o.name)) if _seeded(o) and o.seed is None
           else o for o in graph.ops]
    return graph.replace_ops(ops)


def _seeded(o) -> bool:
    return isinstance(o, Ensemble) or (isinstance(o, Source) and o.source in KINDS)
