"""Per-block resource use under a profile's cost model.

Synapse memory (per axon's list of weights into one block of b compartments):
  dense:  chunks of <= C weights, each ceil((n w + h) / word) words
  sparse: chunks of <= C nonzero weights, each ceil((n (w + ceil(log2 b)) + h) / word) words
  an axon costs the cheaper of the two; an axon with no nonzero weight is not wired
  (a learned table keeps every axon: its weights change).
Input axons: wired axons into the block. Output axons: one per (compartment,
post block it sends to). A shared-weight convolution (:mod:`.layers`): one
input axon a wired pre pixel, its weight sets stored once per core, and one
output axon a pre pixel and post block. Configurations: one compartment and one threshold
configuration per block, one synapse configuration per distinct weight
exponent, one trace configuration per learned table.
"""

from __future__ import annotations

import math

import numpy as np

from .profile import RESOURCES


def _chunks_words(n: np.ndarray | int, bits: int, cost: dict, word: int) -> np.ndarray:
    n = np.asarray(n, dtype=np.int64)
    C = cost["chunk_weights"]
    full, rem = n // C, n % C
    per_full = math.ceil((C * bits + cost["header_bits"]) / word)
    last = np.where(rem > 0, -(-(rem * bits + cost["header_bits"]) // word), 0)
    return full * per_full + last


def dense_words(b: int, cost: dict, word: int) -> int:
    return int(_chunks_words(b, cost["weight_bits"], cost, word))


def table_words(w: np.ndarray, learned: bool, cost: dict, word: int) -> tuple[int, int]:
    """(synapse words, wired input axons) of one table (rows x pre) into one block."""
    b, n_pre = w.shape
    if b == 0 or n_pre == 0:
        return 0, 0
    nz = np.full(n_pre, b) if learned else np.count_nonzero(w, axis=0)
    idx = max(1, math.ceil(math.log2(max(b, 2))))
    dense = _chunks_words(np.full(n_pre, b), cost["weight_bits"], cost, word)
    sparse = _chunks_words(nz, cost["weight_bits"] + idx, cost, word)
    wired = nz > 0
    return int(np.sum(np.minimum(dense, sparse)[wired])), int(np.count_nonzero(wired))


def block_resources(chip, profile) -> list[dict[str, int]]:
    """Resource use of every block of a quantised chip (:class:`.chip.Chip`), in block order."""
    cost, word = profile["synapse_cost"], profile["core"]["word_bits"]
    index = {b.name: i for i, b in enumerate(chip.blocks)}
    use = [dict.fromkeys(RESOURCES, 0) for _ in chip.blocks]
    exps: list[set] = [set() for _ in chip.blocks]
    from .layers import output_axons, words_and_axons

    out_tables: dict[str, list] = {}
    for t in chip.synapses:
        words, axons = words_and_axons(t, cost, word)
        u = use[index[t.block]]
        u["synapse_words"] += words
        u["input_axons"] += axons
        u["trace_configs"] += int(t.learned)
        exps[index[t.block]].update(np.atleast_1d(t.exp).tolist())  # a synapse format per exponent
        if t.pre_kind == "group" and (axons or t.learned):
            out_tables.setdefault(t.pre, []).append(t)
    for i, (b, u) in enumerate(zip(chip.blocks, use)):
        n = b.hi - b.lo
        u["compartments"] = n
        u["output_axons"] = sum(output_axons(t, n) for t in out_tables.get(b.group, []))
        u["compartment_configs"] = 1
        u["threshold_configs"] = 1
        u["synapse_configs"] = len(exps[i])
    return use
