"""Named random streams: every draw nspec makes from an object's seed, in one place.

A stream is the generator of ``SeedSequence(seed, spawn_key=key)``. For a one-number
key ``(i,)`` that is exactly ``SeedSequence(seed).spawn(n)[i]`` for any ``n > i``, so a
stream's numbers depend only on its seed and its key, never on which other streams
exist. Keys are never renumbered: changing one changes every seeded result.

Streams of an ensemble's seed (``Ensemble.seed``, set by the ``seed`` pass):

    key  name                  drawn by
    0    MAX_RATES             nef_build: the neurons' max rates
    1    INTERCEPTS            nef_build: the neurons' intercepts
    2    ENCODERS              nef_build: the encoders
    3    EVAL_POINTS           nef_build: the decoder solve's evaluation points
    4    INITIAL_VOLTAGES      cpu and torch engines: U(0, 1) voltages of spiking neurons
    5    CHIP_SAMPLE_POINTS    loihi (sampling): points in [-1, 1]^d where chip tables are sized

Streams of ``reset(seed)`` (the seed a user gives a simulator), key ``(family, k)``:

    RESET_ENSEMBLES, k    initial voltages of the k-th spiking ensemble
    RESET_LAYERS, k       initial voltages of the k-th spiking layer

Streams of a noise source's seed: chunk ``c`` of white noise is key ``(c,)``; a
band-limited signal is key ``()`` (nspec.noise).

The loihi emulator's stochastic rounding of learned weights is a splitmix64 state per
learning rule, not a numpy generator: :func:`rounding_state`.
"""

from __future__ import annotations

import numpy as np

# streams of an ensemble's seed
MAX_RATES, INTERCEPTS, ENCODERS, EVAL_POINTS, INITIAL_VOLTAGES, CHIP_SAMPLE_POINTS = range(6)
# families of reset(seed)
RESET_ENSEMBLES, RESET_LAYERS = range(2)


def rng(seed: int, *key: int) -> np.random.Generator:
    """The generator of stream ``key`` of ``seed``: ``SeedSequence(seed, spawn_key=key)``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def rounding_state(seed: int, rule: int) -> np.ndarray:
    """The (1,) uint64 splitmix64 state of the ``rule``-th learning rule's rounding on the loihi emulator."""
    ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, rule, 0x10141])
    return np.array([ss.generate_state(1, np.uint64)[0]], dtype=np.uint64)
