"""A small, serialisable description of a distribution of generated arches."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Sequence, Union

import numpy as np

from .arch import AorticArch, _check_arch_type, _check_scale, _check_seed
from .arch_types import PAPER_ARCH_TYPES

#: Seeds are drawn from [0, SEED_RANGE) when no seed list is given (as in the paper).
SEED_RANGE = 2 ** 31

Interval = tuple[float, float]
ScaleSpec = Union[float, Interval, Sequence[Interval]]


def _intervals(name: str, spec: ScaleSpec) -> tuple[Interval, ...]:
    """Normalise a scale spec: a number (fixed), (lo, hi), or a list of (lo, hi) pieces
    whose union is sampled uniformly (e.g. [(0.7, 0.88), (1.12, 1.3)])."""
    if np.isscalar(spec):
        v = _check_scale(name, spec)
        return ((v, v),)
    spec = list(spec)
    if len(spec) == 2 and all(np.isscalar(x) for x in spec):
        spec = [tuple(spec)]
    if not spec:
        raise ValueError(f"{name} needs at least one interval")
    out = []
    for piece in spec:
        if np.isscalar(piece) or len(piece) != 2:
            raise ValueError(f"{name}: each interval must be (lo, hi), got {piece!r}")
        lo, hi = (_check_scale(name, x) for x in piece)
        if hi < lo:
            raise ValueError(f"{name}: interval ({lo:g}, {hi:g}) has hi < lo")
        out.append((lo, hi))
    return tuple(out)


def _sample_union(rng: np.random.Generator, pieces: tuple[Interval, ...]) -> float:
    """Uniform over the union of intervals (a piece is picked in proportion to its width;
    all zero-width pieces are then equally likely)."""
    widths = np.array([hi - lo for lo, hi in pieces])
    total = widths.sum()
    probs = widths / total if total > 0 else np.full(len(pieces), 1.0 / len(pieces))
    lo, hi = pieces[int(rng.choice(len(pieces), p=probs))]
    return float(lo if hi == lo else rng.uniform(lo, hi))


@dataclass(frozen=True)
class GeometryDistribution:
    """Arch types x seeds x scales, sampled uniformly.

    ``arch_types``: types to pick from uniformly (default the paper's six; "V" resolves to
    Va / Vb inside the generator). ``seeds``: a seed list, or ``None`` for every seed of
    ``seed_range`` = [lo, hi) (default the full range [0, 2**31); two disjoint ranges give a
    training and an evaluation distribution that share no arch). ``width_scale`` / ``height_scale`` /
    ``diameter_scale``: a number, an interval (lo, hi), or a union of intervals, within
    :data:`~endoarch.anatomy.arch.SCALE_RANGE`. ``sample(rng)`` draws type, seed, width, height and
    diameter scale in that order.
    """

    arch_types: tuple[str, ...] = PAPER_ARCH_TYPES
    seeds: tuple[int, ...] | None = None
    width_scale: tuple[Interval, ...] = ((0.7, 1.3),)
    height_scale: tuple[Interval, ...] = ((0.7, 1.3),)
    diameter_scale: tuple[Interval, ...] = ((1.0, 1.0),)
    seed_range: tuple[int, int] = (0, SEED_RANGE)
    metadata: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self):
        types = (self.arch_types,) if isinstance(self.arch_types, str) else self.arch_types
        types = tuple(_check_arch_type(t) for t in types)
        if not types:
            raise ValueError("arch_types must name at least one type")
        object.__setattr__(self, "arch_types", types)
        if self.seeds is not None:
            seeds = (self.seeds,) if np.isscalar(self.seeds) else self.seeds
            seeds = tuple(_check_seed(s) for s in seeds)
            if not seeds:
                raise ValueError("seeds must be None (full range) or a non-empty list")
            object.__setattr__(self, "seeds", seeds)
        for name in ("width_scale", "height_scale", "diameter_scale"):
            object.__setattr__(self, name, _intervals(name, getattr(self, name)))
        try:
            lo, hi = (int(x) for x in self.seed_range)
        except (TypeError, ValueError):
            raise ValueError(f"seed_range must be [lo, hi) of two integers, got {self.seed_range!r}") from None
        if not 0 <= lo < hi <= SEED_RANGE:
            raise ValueError(f"seed_range must satisfy 0 <= lo < hi <= 2**31, got [{lo}, {hi})")
        object.__setattr__(self, "seed_range", (lo, hi))

    # ------------------------------------------------------------------ sampling
    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        """Keyword arguments for :meth:`AorticArch.generate`."""
        arch_type = self.arch_types[int(rng.integers(len(self.arch_types)))]
        if self.seeds is None:
            seed = int(rng.integers(*self.seed_range))
        else:
            seed = self.seeds[int(rng.integers(len(self.seeds)))]
        return {"arch_type": arch_type, "seed": seed,
                "width_scale": _sample_union(rng, self.width_scale),
                "height_scale": _sample_union(rng, self.height_scale),
                "diameter_scale": _sample_union(rng, self.diameter_scale)}

    def sample(self, rng: np.random.Generator) -> AorticArch:
        return AorticArch.generate(**self.sample_params(rng))

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        return {"arch_types": list(self.arch_types),
                "seeds": None if self.seeds is None else list(self.seeds),
                "width_scale": [list(p) for p in self.width_scale],
                "height_scale": [list(p) for p in self.height_scale],
                "diameter_scale": [list(p) for p in self.diameter_scale],
                "seed_range": list(self.seed_range),
                "metadata": dict(self.metadata)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "GeometryDistribution":
        known = {"arch_types", "seeds", "width_scale", "height_scale", "diameter_scale",
                 "seed_range", "metadata"}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown GeometryDistribution keys: {sorted(unknown)}")
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> "GeometryDistribution":
        return cls.from_dict(json.loads(text))

    # ------------------------------------------------------------------ presets
    @classmethod
    def paper(cls, diameter_scale: float = 0.75, seed_range: tuple[int, int] = (0, SEED_RANGE)) -> "GeometryDistribution":
        """The paper's training set: six types, all seeds (of ``seed_range``), scales 0.7-1.3."""
        return cls(diameter_scale=diameter_scale, seed_range=seed_range)
