"""Named truths about perceived states, shared by the worlds that can say them.

A world with a ``facts(points)`` method (MiniGrid, Taxi) names boolean facts of each
perceived state. From those come its known sub-goals (:func:`fact_predicate`) and the
words of its goals' labels (:func:`agreed_phrases`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

__all__ = ["Phrase", "agreed_phrases", "fact_predicate"]

Phrase = tuple[str, str, str | None]
"""A fact's name, its words when nearly all states hold it, and (or None) when nearly none do."""

Facts = Callable[[np.ndarray], Mapping[str, np.ndarray]]


def fact_predicate(facts: Facts, name: str) -> Callable[[np.ndarray], np.ndarray]:
    """The predicate ``name`` of ``facts``: states (n, D) -> (n,) booleans."""
    return lambda points: facts(points)[name]


def agreed_phrases(
    facts: Mapping[str, np.ndarray], phrases: Sequence[Phrase], agreement: float
) -> list[str]:
    """The words of every fact (of ``phrases``, in order, those ``facts`` has) that at least
    ``agreement`` of the states hold, or (when it has words for that) at most ``1 -
    agreement`` hold."""
    words = []
    for name, yes, no in phrases:
        if name not in facts:
            continue
        share = float(np.mean(facts[name]))
        if share >= agreement:
            words.append(yes)
        elif no is not None and share <= 1.0 - agreement:
            words.append(no)
    return words
