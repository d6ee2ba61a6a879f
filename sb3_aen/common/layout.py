"""Which parts of an agent's observation are its own state, its partners' state and shared features.

AEN-TD3 splits the observation x = (s^i, s^{-i} [, shared]) of agent i: the actor reads s^i, the Action
Estimation Network reads s^{-i}, the critics read all of x. The split is data, not convention, so it is
explicit, validated against the spaces and saved in every zip.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

Span = tuple[int, int]


def _as_spans(name: str, value: Any) -> tuple[Span, ...]:
    """Accept ``(start, stop)``, ``slice``, or a list of those; return a tuple of (start, stop) pairs."""
    if value is None:
        return ()
    if isinstance(value, slice):
        value = [value]
    elif (
        isinstance(value, Sequence)
        and len(value) == 2
        and all(isinstance(v, (int, np.integer)) for v in value)
    ):
        value = [tuple(value)]
    spans = []
    for item in value:
        if isinstance(item, slice):
            if item.step not in (None, 1):
                raise ValueError(f"ObservationLayout.{name}: slice {item} has a step; only contiguous slices are allowed")
            item = (item.start if item.start is not None else 0, item.stop)
        if not (isinstance(item, Sequence) and len(item) == 2):
            raise ValueError(f"ObservationLayout.{name}: {item!r} is not a (start, stop) pair or a slice")
        start, stop = item
        if start is None or stop is None:
            raise ValueError(f"ObservationLayout.{name}: slice {item!r} needs an explicit start and stop")
        start, stop = int(start), int(stop)
        if start < 0 or stop <= start:
            raise ValueError(f"ObservationLayout.{name}: slice ({start}, {stop}) is empty or negative")
        spans.append((start, stop))
    return tuple(spans)


@dataclass(frozen=True)
class ObservationLayout:
    """Index ranges of a flat observation vector.

    :param own: the agent's own state s^i, one ``(start, stop)`` range or a list of them.
    :param partners: the partners' state s^{-i}; a list of ranges, one per partner, in partner order.
    :param shared: optional shared features (object height, tilt, ...), read only by the critics.
    """

    own: tuple[Span, ...]
    partners: tuple[Span, ...]
    shared: tuple[Span, ...] = field(default=())

    def __init__(self, own: Any, partners: Any, shared: Any = None) -> None:
        object.__setattr__(self, "own", _as_spans("own", own))
        object.__setattr__(self, "partners", _as_spans("partners", partners))
        object.__setattr__(self, "shared", _as_spans("shared", shared))
        if not self.own:
            raise ValueError("ObservationLayout.own is empty: the actor needs the agent's own state")
        if not self.partners:
            raise ValueError("ObservationLayout.partners is empty: the AEN needs the partners' state")
        taken: dict[int, str] = {}
        for name in ("own", "partners", "shared"):
            for start, stop in getattr(self, name):
                for k in range(start, stop):
                    if k in taken:
                        raise ValueError(
                            f"ObservationLayout: index {k} is in both '{taken[k]}' and '{name}' (slices overlap)"
                        )
                    taken[k] = name

    # ----------------------------------------------------------------------------------------------
    @staticmethod
    def _indices(spans: Iterable[Span]) -> np.ndarray:
        idx = [np.arange(a, b) for a, b in spans]
        return np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)

    @property
    def own_indices(self) -> np.ndarray:
        return self._indices(self.own)

    @property
    def partner_indices(self) -> np.ndarray:
        return self._indices(self.partners)

    @property
    def shared_indices(self) -> np.ndarray:
        return self._indices(self.shared)

    @property
    def own_dim(self) -> int:
        return len(self.own_indices)

    @property
    def partner_dim(self) -> int:
        return len(self.partner_indices)

    @property
    def obs_dim(self) -> int:
        """Smallest observation size this layout fits (one past the highest index it names)."""
        return max(b for _, b in (*self.own, *self.partners, *self.shared))

    def validate(self, observation_space: spaces.Space) -> None:
        """Raise ``ValueError`` naming the problem if the layout does not fit ``observation_space``."""
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(
                f"ObservationLayout needs a flat Box observation space, got {observation_space}"
            )
        n = observation_space.shape[0]
        for name in ("own", "partners", "shared"):
            for start, stop in getattr(self, name):
                if stop > n:
                    raise ValueError(
                        f"ObservationLayout.{name}: slice ({start}, {stop}) is out of range for an observation of size {n}"
                    )
        covered = self.own_dim + self.partner_dim + len(self.shared_indices)
        if covered != n:
            missing = sorted(set(range(n)) - set(self.own_indices) - set(self.partner_indices) - set(self.shared_indices))
            raise ValueError(
                f"ObservationLayout covers {covered} of the observation's {n} entries; indices {missing} belong to "
                "no slice (declare them as 'shared' if the critics should see them)"
            )

    # ----------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, list[list[int]]]:
        return {
            "own": [list(s) for s in self.own],
            "partners": [list(s) for s in self.partners],
            "shared": [list(s) for s in self.shared],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ObservationLayout:
        unknown = set(data) - {"own", "partners", "shared"}
        if unknown:
            raise ValueError(f"ObservationLayout: unknown keys {sorted(unknown)}")
        return cls(
            own=[tuple(s) for s in data["own"]],
            partners=[tuple(s) for s in data["partners"]],
            shared=[tuple(s) for s in data.get("shared", [])] or None,
        )

    @classmethod
    def coerce(cls, value: ObservationLayout | dict[str, Any]) -> ObservationLayout:
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            return cls.from_dict(value)
        raise ValueError(f"observation_layout must be an ObservationLayout or a dict, got {type(value).__name__}")

    @classmethod
    def consecutive(cls, own_dim: int, partner_dims: Sequence[int], shared_dim: int = 0) -> ObservationLayout:
        """Layout of x = (s^i, s^{p1}, s^{p2}, ..., shared), the order the coordinator's views use."""
        spans = []
        start = own_dim
        for d in partner_dims:
            spans.append((start, start + d))
            start += d
        shared = [(start, start + shared_dim)] if shared_dim else None
        return cls(own=(0, own_dim), partners=spans, shared=shared)
