"""Evaluation sets: fixed, reachable (geometry, target) combinations, one per episode.

The paper evaluates its policies on 1000 fixed episodes whose geometry/target combinations were
preselected as reachable (76.3 % of random draws could be navigated manually within 19 s).
:func:`make_evalset` reproduces that selection with the scripted expert
(:class:`endoarch.control.ExpertController`) in place of the human operator: it draws
combinations from a :class:`~endoarch.anatomy.GeometryDistribution` with a seeded numpy
Generator and keeps those the expert reaches within ``max_steps`` control steps (143 steps =
19 s at 7.5 Hz). An :class:`EvalSet` is plain data (JSON); ``AorticArchNav(evalset=...)``
replays it deterministically, one entry per reset.
"""

from __future__ import annotations

import functools
import json
import os
from typing import Any, Iterator, NamedTuple, Sequence

import numpy as np

from endoarch.anatomy import AorticArch, GeometryDistribution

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


# --------------------------------------------------------------------------- making one

def make_evalset(distribution: GeometryDistribution | dict | None = None, n: int = 1000, seed: int = 0,
                 max_steps: int = 143, progress: bool = True, *, env_kwargs: dict | None = None,
                 max_draws: int | None = None, target_branches: Sequence[str] | None = None,
                 controller_factory=None, expert: str = "lookahead", expert_kwargs: dict | None = None,
                 workers: int = 1, cache_dir=None) -> EvalSet:
    """Draw geometry/target combinations and keep the ones the expert reaches.

    ``distribution``: a GeometryDistribution (or its dict; None = ``GeometryDistribution.paper()``).
    Combinations are drawn with ``numpy.random.default_rng(seed)`` (geometry parameters, then a
    target uniformly over the arch's target candidates, optionally restricted to
    ``target_branches``) until ``n`` are kept or ``max_draws`` (default ``20 * n``) were tried;
    a combination is kept when the expert reaches it within ``max_steps`` control steps in
    ``AorticArchNav(mode="eval", max_episode_steps=max_steps, **env_kwargs)``. The metadata
    records the distribution, seed, max_steps, the numbers drawn and kept and ``fraction_kept``
    (the paper kept 76.3 % of random combinations).

    The selector: ``expert="lookahead"`` (default) is :class:`endoarch.control.LookaheadExpert`,
    the scripted expert that tries short manoeuvres on the simulation where it gets stuck (the
    reachability oracle: about 30 s per combination on one core), ``"scripted"`` the plain
    :class:`endoarch.control.ExpertController` (a few seconds); ``expert_kwargs`` go to its
    constructor; both are recorded in the metadata. ``controller_factory``: instead, any
    ``() -> controller`` with ``reset(env)`` and ``act(env)``.

    ``workers``: processes that run the episodes (the draws stay the seeded generator's and are
    kept in draw order, so the set does not depend on ``workers``; the default experts only).
    ``progress``: a tqdm bar (on stderr).
    """
    from endoarch.envs.aortic_arch_nav import AorticArchNav
    if distribution is None:
        distribution = GeometryDistribution.paper()
    elif isinstance(distribution, dict):
        distribution = GeometryDistribution.from_dict(distribution)
    elif not isinstance(distribution, GeometryDistribution):
        raise ValueError(f"distribution must be a GeometryDistribution or its dict, got {distribution!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    max_draws = 20 * int(n) if max_draws is None else int(max_draws)
    from endoarch.control import run_expert_episode
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if controller_factory is None:
        if expert not in EXPERTS:
            raise ValueError(f"expert must be one of {sorted(EXPERTS)}, got {expert!r}")
        expert_kwargs = dict(expert_kwargs or {})
        _expert_class(expert)(**expert_kwargs)  # bad keywords fail here, before any drawing
        controller_factory = functools.partial(_make_expert, expert, expert_kwargs)
        selector = EXPERTS[expert]
    elif expert_kwargs or workers > 1:
        raise ValueError("expert_kwargs and workers go with the default experts: not with controller_factory")
    else:
        selector = getattr(controller_factory, "__qualname__", repr(controller_factory))
    kw = dict(env_kwargs or {})
    kw.setdefault("mode", "eval")
    kw["max_episode_steps"] = int(max_steps)
    if cache_dir is not None:
        kw["cache_dir"] = cache_dir
    env = AorticArchNav(distribution, **kw)  # also checks env_kwargs before any drawing
    rng = np.random.default_rng(seed)
    branches = None if target_branches is None else tuple(target_branches)

    def draws():
        """The seeded draws: (geometry parameters, target branch, target point) or None for an
        arch without target candidates (counted as drawn)."""
        while True:
            params = distribution.sample_params(rng)
            arch = AorticArch.generate(**params)
            cands = arch.target_candidates
            if branches is not None:
                cands = {k: v for k, v in cands.items() if k in branches}
            if not cands:
                yield None
                continue
            sizes = np.array([len(p) for p in cands.values()])
            k = int(rng.integers(sizes.sum()))
            i = int(np.searchsorted(np.cumsum(sizes), k, side="right"))
            name = list(cands)[i]
            yield params, name, cands[name][k - int(sizes[:i].sum())].copy()

    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=int(n), desc="evalset", unit="kept")
    kept = EvalSet()
    drawn = 0
    steps_kept = []
    pool = None
    if workers > 1:
        import multiprocessing
        pool = multiprocessing.get_context("spawn").Pool(
            int(workers), initializer=_worker_init, initargs=(distribution.to_dict(), kw, expert, expert_kwargs))
    source = draws()
    try:
        while len(kept) < n and drawn < max_draws:
            # a batch of draws (one per worker, or one), run, then kept in draw order
            batch = [next(source) for _ in range(min(int(workers), max_draws - drawn))]
            jobs = [d for d in batch if d is not None]
            if pool is not None:
                results = pool.map(_worker_episode, [(p, b, list(map(float, t))) for p, b, t in jobs])
            else:
                results = [run_expert_episode(env, options={"geometry": p, "target": (b, t)},
                                              controller=controller_factory()) for p, b, t in jobs]
            results = iter(results)
            for d in batch:
                if len(kept) >= n:
                    break
                drawn += 1
                if d is None:
                    continue
                info = next(results)
                if info["success"]:
                    kept.append(*d)
                    steps_kept.append(int(info["steps"]))
                    if bar is not None:
                        bar.update(1)
            if bar is not None:
                bar.set_postfix(kept=f"{len(kept)}/{drawn}", fraction=f"{len(kept) / drawn:.3f}")
    finally:
        if pool is not None:
            pool.terminate()
        if bar is not None:
            bar.close()
        env.close()
    kept.metadata = {"distribution": distribution.to_dict(), "seed": int(seed), "max_steps": int(max_steps),
                     "target_branches": None if branches is None else list(branches),
                     "env_kwargs": _plain({k: v for k, v in kw.items() if k != "cache_dir"}),
                     "drawn": drawn, "kept": len(kept),
                     "fraction_kept": len(kept) / drawn if drawn else 0.0,
                     "mean_steps_kept": float(np.mean(steps_kept)) if steps_kept else None,
                     "selector": selector,
                     "expert_kwargs": _plain(expert_kwargs) if expert_kwargs is not None else None}
    return kept


# the default selectors (make_evalset's ``expert``)
EXPERTS = {"lookahead": "endoarch.control.LookaheadExpert", "scripted": "endoarch.control.ExpertController"}


def _expert_class(name: str):
    from endoarch import control
    return getattr(control, EXPERTS[name].rsplit(".", 1)[1])


def _make_expert(name: str, kwargs: dict):
    return _expert_class(name)(**kwargs)


_WORKER: dict = {}


def _worker_init(distribution: dict, env_kwargs: dict, expert: str, expert_kwargs: dict) -> None:
    from endoarch.envs.aortic_arch_nav import AorticArchNav
    _WORKER["env"] = AorticArchNav(GeometryDistribution.from_dict(distribution), **env_kwargs)
    _WORKER["expert"] = (expert, expert_kwargs)


def _worker_episode(job) -> dict:
    from endoarch.control import run_expert_episode
    params, branch, point = job
    info = run_expert_episode(_WORKER["env"], options={"geometry": params, "target": (branch, np.asarray(point))},
                              controller=_make_expert(*_WORKER["expert"]))
    return {"success": bool(info["success"]), "steps": int(info["steps"])}
