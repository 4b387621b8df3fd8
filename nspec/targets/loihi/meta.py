"""Tables the Loihi passes keep beside the IR, in the graph's ``meta``.

``meta`` values go through the IR serializer, which stores arrays inside
tuples in the artifact's ``.npz``; so tables are frozen into nested tuples
(a dict as ``("{}", (key, value), ...)``, a list as ``("[]", ...)``) and thawed
back into dicts and lists. Keys: ``loihi.profile`` (the checked profile data),
``loihi.split`` (host/chip partition), ``loihi.chip`` (blocks, compartment
configs, quantised synapse tables), ``loihi.placement`` (cores and chips).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ...ir import Graph


def freeze(v: Any) -> Any:
    if isinstance(v, dict):
        return ("{}",) + tuple((str(k), freeze(x)) for k, x in v.items())
    if isinstance(v, list):
        return ("[]",) + tuple(freeze(x) for x in v)
    if isinstance(v, np.ndarray):
        out = np.array(v)
        out.setflags(write=False)
        return out
    if isinstance(v, (np.integer, np.floating, np.bool_)):
        return v.item()
    return v


def thaw(v: Any) -> Any:
    if isinstance(v, tuple) and v and isinstance(v[0], str) and v[0] in ("{}", "[]"):
        if v[0] == "{}":
            return {k: thaw(x) for k, x in v[1:]}
        return [thaw(x) for x in v[1:]]
    if isinstance(v, list):  # a serializer round trip may turn tuples into lists
        return [thaw(x) for x in v]
    return v


def get(graph: Graph, key: str, default: Any = None) -> Any:
    for k, v in graph.meta:
        if k == key:
            return thaw(v)
    return default


def put(graph: Graph, key: str, value: Any) -> Graph:
    meta = tuple((k, v) for k, v in graph.meta if k != key) + ((key, freeze(value)),)
    return dataclasses.replace(graph, meta=meta)
