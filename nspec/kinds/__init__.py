"""Kinds: one definition per kind of neuron, synapse and layer, read by every layer and target.

A kind is a frozen object declaring what the kind *is* (its parameters, its
state, its maths as plain numpy); a :class:`Registry` holds the kinds of one
sort in registration order. The spec models, the IR, lowering, the NEF
build, training and every target read the registry instead of listing kinds
themselves. Targets register what they execute per kind in a
:class:`Table`; a target's capabilities are derived from its tables, so a
kind a target has no entry for is refused (NS401) without a hand-written
check, and a kind a target cannot express carries its reason in the table.

Adding a kind: one module under ``nspec/kinds/<sort>/`` that registers the
definition, plus one entry in each target's table (or a declared refusal).
"""

from __future__ import annotations

from typing import Generic, Iterator, TypeVar

K = TypeVar("K")
V = TypeVar("V")


class Registry(Generic[K]):
    """Kinds of one sort (``what``: "neuron", "synapse", "layer"), by name, in registration order."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._kinds: dict[str, K] = {}

    def register(self, kind: K) -> K:
        name = kind.name  # type: ignore[attr-defined]
        if name in self._kinds:
            raise ValueError(f"{self.what} kind '{name}' is defined twice")
        self._kinds[name] = kind
        return kind

    def __getitem__(self, name: str) -> K:
        try:
            return self._kinds[name]
        except KeyError:
            raise KeyError(f"unknown {self.what} kind '{name}'; known: {', '.join(self._kinds)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._kinds

    def __iter__(self) -> Iterator[str]:
        return iter(self._kinds)

    def __len__(self) -> int:
        return len(self._kinds)

    def names(self) -> tuple[str, ...]:
        return tuple(self._kinds)

    def values(self) -> tuple[K, ...]:
        return tuple(self._kinds.values())


class Table(Generic[V]):
    """What one target does with each kind (or op class) of one sort: an entry, or a declared refusal.

    ``entries[key]`` is whatever the target runs for that key (a kernel, a builder);
    ``refusals[key]`` says why the target cannot (the note of the NS401 a spec gets);
    ``otherwise`` is the refusal of every key without an entry, where one reason covers
    them all (a chip that runs only its own neuron models). A key with neither is a gap,
    which the completeness test reports.
    """

    def __init__(self, what: str, target: str, otherwise: str | None = None) -> None:
        self.what = what
        self.target = target
        self.entries: dict[str, V] = {}
        self.refusals: dict[str, str] = {}
        self.otherwise = otherwise  # the refusal of every key without an entry, where one reason covers them

    def register(self, key: str, entry: V) -> V:
        if key in self.entries or key in self.refusals:
            raise ValueError(f"target '{self.target}' registers {self.what} '{key}' twice")
        self.entries[key] = entry
        return entry

    def refuse(self, key: str, why: str) -> None:
        if key in self.entries or key in self.refusals:
            raise ValueError(f"target '{self.target}' registers {self.what} '{key}' twice")
        self.refusals[key] = why

    def __getitem__(self, key: str) -> V:
        try:
            return self.entries[key]
        except KeyError:
            why = self.refusal(key) or "no entry"
            raise KeyError(f"target '{self.target}' has no {self.what} '{key}' ({why})") from None

    def __contains__(self, key: object) -> bool:
        return key in self.entries

    def supported(self) -> frozenset[str]:
        return frozenset(self.entries)

    def refusal(self, key: str) -> str | None:
        """Why the target refuses ``key`` (None: it has an entry, or nothing was declared)."""
        if key in self.entries:
            return None
        return self.refusals.get(key, self.otherwise)


__all__ = ["Registry", "Table"]
