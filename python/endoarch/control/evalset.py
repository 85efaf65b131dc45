"""Making an evaluation set: the seeded draws, kept where the privileged expert reaches the target.

The paper evaluates its policies on fixed episodes whose geometry/target combinations were
preselected as reachable (76.3 % of random draws could be navigated manually within 19 s).
:func:`make_evalset` reproduces that selection with a scripted expert in place of the human
operator and returns an :class:`endoarch.envs.evalset.EvalSet`, the plain data that
``AorticArchNav(evalset=...)`` replays. It lives here, above the environments, because it drives
the environment with the controllers of this package.
"""

from __future__ import annotations

import functools
from typing import Sequence

import numpy as np

from endoarch.anatomy import AorticArch, GeometryDistribution
from endoarch.envs.aortic_arch_nav import AorticArchNav
from endoarch.envs.evalset import EvalSet, _plain

from .expert import ExpertController, run_expert_episode
from .lookahead import LookaheadExpert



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
    reachability oracle: 1-5 s per combination on one core, the most where it is stuck),
    ``"scripted"`` the plain :class:`endoarch.control.ExpertController` (under a second);
    ``expert_kwargs`` go to its
    constructor; both are recorded in the metadata. ``controller_factory``: instead, any
    ``() -> controller`` with ``reset(env)`` and ``act(env)``.

    ``workers``: processes that run the episodes (the draws stay the seeded generator's and are
    kept in draw order, so the set does not depend on ``workers``; the default experts only).
    ``progress``: a tqdm bar (on stderr).
    """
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


# the default selectors (make_evalset's ``expert``): the class, and the name the metadata records
_EXPERT_CLASSES = {"lookahead": LookaheadExpert, "scripted": ExpertController}
EXPERTS = {name: f"endoarch.control.{cls.__name__}" for name, cls in _EXPERT_CLASSES.items()}


def _expert_class(name: str):
    return _EXPERT_CLASSES[name]


def _make_expert(name: str, kwargs: dict):
    return _expert_class(name)(**kwargs)


_WORKER: dict = {}


def _worker_init(distribution: dict, env_kwargs: dict, expert: str, expert_kwargs: dict) -> None:
    _WORKER["env"] = AorticArchNav(GeometryDistribution.from_dict(distribution), **env_kwargs)
    _WORKER["expert"] = (expert, expert_kwargs)


def _worker_episode(job) -> dict:
    params, branch, point = job
    info = run_expert_episode(_WORKER["env"], options={"geometry": params, "target": (branch, np.asarray(point))},
                              controller=_make_expert(*_WORKER["expert"]))
    return {"success": bool(info["success"]), "steps": int(info["steps"])}
