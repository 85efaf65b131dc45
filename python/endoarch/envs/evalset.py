"""Evaluation sets: fixed, reachable (geometry, target) combinations, one per episode.

The paper evaluates its policies on 1000 fixed episodes whose geometry/target combinations were
preselected as reachable (76.3 % of random draws could be navigated manually within 19 s). An
:class:`EvalSet` is that list as plain data (JSON); ``AorticArchNav(evalset=...)`` replays it
deterministically, one entry per reset. Making one needs the controllers that drive the env, so
it lives above the environments: :func:`endoarch.control.evalset.make_evalset` (the
``endoarch-evalset`` command) keeps the draws that the scripted expert reaches within 143
control steps (19 s at 7.5 Hz).
"""

from __future__ import annotations

import json
import os
from typing import Any, Iterator, NamedTuple, Sequence

import numpy as np

from endoarch.anatomy import AorticArch

FORMAT = "endoarch-evalset"
VERSION = 1
_GEOMETRY_KEYS = ("arch_type", "seed", "width_scale", "height_scale", "diameter_scale", "rotation")


class EvalEntry(NamedTuple):
    """One episode of an eval set: ``AorticArch.generate`` arguments, target branch, target (mm)."""

    geometry: dict
    target_branch: str
    target_point: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"geometry": _plain(self.geometry), "target_branch": str(self.target_branch),
                "target_point": [float(x) for x in self.target_point]}


def _plain(value):
    """JSON-ready copy: numpy scalars and arrays become Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _entry(item, i: int) -> EvalEntry:
    """An EvalEntry from an EvalEntry, a 3-sequence or a dict (as written by to_dict)."""
    if isinstance(item, dict):
        missing = {"geometry", "target_branch", "target_point"} - set(item)
        if missing:
            raise ValueError(f"eval set entry {i}: missing {sorted(missing)}")
        geometry, branch, point = item["geometry"], item["target_branch"], item["target_point"]
    else:
        try:
            geometry, branch, point = item
        except (TypeError, ValueError):
            raise ValueError(f"eval set entry {i} must be (geometry dict, target branch, target point), "
                             f"got {item!r}") from None
    if not isinstance(geometry, dict) or not {"arch_type", "seed"} <= set(geometry) \
            or set(geometry) - set(_GEOMETRY_KEYS):
        raise ValueError(f"eval set entry {i}: geometry must be a dict of AorticArch.generate arguments "
                         f"(arch_type, seed and optionally {list(_GEOMETRY_KEYS[2:])}), got {geometry!r}")
    if not isinstance(branch, str) or not branch:
        raise ValueError(f"eval set entry {i}: target_branch must be a branch name, got {branch!r}")
    point = np.asarray(point, dtype=float)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"eval set entry {i}: target_point must be 3 finite numbers (mm), got {point!r}")
    return EvalEntry(dict(geometry), branch, point.copy())


class EvalSet(Sequence):
    """An ordered list of :class:`EvalEntry` (geometry generate-params dict, target branch, target
    point in mm) plus ``metadata`` (how it was made: distribution, seed, max_steps, drawn, kept,
    fraction_kept). Indexing, ``len`` and iteration work as on a list."""

    def __init__(self, entries: Sequence = (), metadata: dict | None = None):
        self.entries: list[EvalEntry] = [_entry(e, i) for i, e in enumerate(entries)]
        self.metadata: dict[str, Any] = dict(metadata or {})

    # ------------------------------------------------------------------ sequence
    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return EvalSet(self.entries[i], self.metadata)
        return self.entries[i]

    def __iter__(self) -> Iterator[EvalEntry]:
        return iter(self.entries)

    def __eq__(self, other) -> bool:
        if not isinstance(other, EvalSet) or len(self) != len(other):
            return False
        return all(a.geometry == b.geometry and a.target_branch == b.target_branch
                   and np.array_equal(a.target_point, b.target_point) for a, b in zip(self, other))

    def __repr__(self) -> str:
        frac = self.metadata.get("fraction_kept")
        extra = f", fraction_kept={frac:.3f}" if isinstance(frac, float) else ""
        return f"EvalSet({len(self)} entries{extra})"

    def append(self, geometry: dict, target_branch: str, target_point) -> None:
        self.entries.append(_entry((geometry, target_branch, target_point), len(self.entries)))

    def arch(self, i: int) -> AorticArch:
        """The generated arch of entry ``i``."""
        return AorticArch.generate(**self.entries[i].geometry)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION, "metadata": _plain(self.metadata),
                "entries": [e.to_dict() for e in self.entries]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "EvalSet":
        if not isinstance(d, dict) or "entries" not in d:
            raise ValueError("not an eval set: expected a JSON object with an 'entries' list")
        if d.get("format", FORMAT) != FORMAT:
            raise ValueError(f"not an eval set: format {d.get('format')!r}")
        if not isinstance(d["entries"], list):
            raise ValueError("eval set 'entries' must be a list")
        return cls(d["entries"], d.get("metadata"))

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_json(cls, text: str) -> "EvalSet":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"eval set JSON does not parse: {e}") from None
        return cls.from_dict(d)

    def save(self, path) -> None:
        with open(path, "w") as f:
            f.write(self.to_json(indent=1))
            f.write("\n")

    @classmethod
    def load(cls, path) -> "EvalSet":
        with open(path) as f:
            return cls.from_json(f.read())


def as_evalset(value) -> EvalSet:
    """An EvalSet, or the path (str / PathLike) of its JSON file -> EvalSet; else ValueError."""
    if isinstance(value, EvalSet):
        if len(value) == 0:
            raise ValueError("evalset must hold at least one entry")
        return value
    if isinstance(value, (str, os.PathLike)):
        path = os.fspath(value)
        if not os.path.isfile(path):
            raise ValueError(f"evalset: no such file {path!r} (make one with endoarch-evalset)")
        try:
            es = EvalSet.load(path)
        except ValueError as e:
            raise ValueError(f"evalset {path!r}: {e}") from None
        if len(es) == 0:
            raise ValueError(f"evalset {path!r} holds no entries")
        return es
    raise ValueError(f"evalset must be None, an EvalSet or the path of its JSON file, got {value!r}")
