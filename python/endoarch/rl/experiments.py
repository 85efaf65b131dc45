"""The paper's generalisation experiments (its Fig. 8) as grids of training runs.

Three experiments, each a grid of cells (embedder x training set) trained with the same recipe
and budget and evaluated with ONE protocol, a fixed eval set of geometry/target combinations:

- ``seed-count``: type I arches at scale 1, training on the finite seed set [0, n) for each
  count n, plus a baseline that draws a new seed from [0, 2**30) for every arch; evaluated on
  combinations from seeds in [2**30, 2**31), never trained on, that the look-ahead expert
  reaches within 143 steps (``endoarch.control.LookaheadExpert``).
- ``scale-interpolation``: type I, the single seed 13; training on the two ends of the
  width/height scale range 0.7-1.3, a fraction p of it in all (p = 60%: 0.7-0.88 and
  1.12-1.3); evaluated over the whole 0.7-1.3 range.
- ``scale-extrapolation``: the same, training on the middle (p = 60%: 0.82-1.18); the full
  range (p = 100%) is its baseline.

Width and height scale get the same training intervals and are drawn independently (the
generator scales them independently, as the paper's). Both scale experiments share one eval set.

Files. Each cell is an ordinary training run (``endoarch.rl.train``) in
``RUNS/<experiment>/<cell>/`` (``runs/`` is not committed: checkpoints and replays stay there).
The small files of a finished cell (``config.json``, ``eval.csv``, ``summary.json``,
``curves.png``) are copied to ``RESULTS/<experiment>/cells/<cell>/``; the best cell's
``best.pt`` (by final evaluation) to ``RESULTS/<experiment>/best.pt`` if under 10 MB; the grid is
collected into ``RESULTS/<experiment>/table.csv``, ``table.md`` and ``figure.png``. The eval sets
live in ``RESULTS/evalsets/<protocol>.json`` (made once with :meth:`Experiment.build_evalset`).
A cell is *done* when its ``summary.json`` exists in either place (so a checkout with the
committed results knows which cells are done), *partial* when its run directory exists without
one (it resumes from its last checkpoint, or starts over if it had none), *todo* otherwise.
The full-range cells (p100) of the two scale experiments are one training run: a cell whose
*twin* in the other experiment (same eval set, training set and settings) is done counts as
done, and its files are copied from the twin.

Recipe and budget: the quick preset (``rl/config.py``: small networks, rewards x20, window
sampling, 150-step training and evaluation episodes, targets in the lsa or the lcca: with all
five branches 15 minutes do not get beyond pushing straight ahead) with ``total_steps`` = the
cell budget, ``max_minutes`` a cap against a stalled cell, one evaluation halfway and one at
the end, one update per 4 steps held by ``max_update_lag`` (so that every cell gets the same
updates, see STEPS_PER_UPDATE), and each training arch kept for 4 episodes
(``geometry_change_interval``, from the full-variation recipe: a new arch costs about 0.7 s
before its first step, which would dominate cells with many seeds). The budget is 300k
exploration steps, capped at 60 minutes (a cap that should never bind: every cell gets the
same steps). The quick run's curve (``results/quick/eval.csv``) was at 20-35% on held-out
arches after 150k steps and 50% after 233k, still climbing. A new arch (meshing, the
simulation and its first distance-field bricks) costs about as much as its four episodes, so
cells with many or random seeds, and every scale cell, explore more slowly than cells whose
arches repeat. On this 2-core machine a cell takes 11-20 minutes with its two evaluations when
nothing else runs (lstm cells up to 38 beside other work), and the three default grids' 40
cells (16 seed-count, 12 per scale experiment) 10-20 hours. The table reports the final
evaluation (not the best one, which is selected on the same eval set) and the halfway one.
"""

from __future__ import annotations

import ast
import csv
import fnmatch
import json
import math
import re
import shlex
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from .config import PRESETS, TrainConfig, apply_overrides
from .evaluation import wilson_interval

FULL_RANGE = (0.7, 1.3)
TRAIN_SEED_RANGE = [0, 2**30]
HELD_OUT_SEED_RANGE = [2**30, 2**31]
# Every cell makes one update per 4 steps, exploration waiting for a learner that falls 100
# updates behind (TrainConfig.max_update_lag): free, the learner shares the 2 cores with the
# worker and makes several times fewer updates beside a fast worker (few seeds: no new arches to
# build) than beside a slow one, for the same steps (results/seed-count/pilot).
STEPS_PER_UPDATE = 4.0
MAX_UPDATE_LAG = 100
DEFAULT_STEPS = 300_000
DEFAULT_MAX_MINUTES = 60.0
EMBEDDERS = ("lstm", "ff", "none")
SMALL_FILES = ("config.json", "eval.csv", "summary.json", "curves.png")
# The learner's scalars of a cell's TensorBoard log, exported beside its small files as
# learner.csv (by exploration step), so that a committed cell shows how its critic fared.
LEARNER_TAGS = ("train/q1_loss", "train/q2_loss", "train/q_mean", "train/alpha", "train/entropy",
                "train/policy_loss", "train/q_target_clipped")  # the last only with q_target_range
BEST_MAX_BYTES = 10 * 2**20
# A cell whose critic's Q1 loss went above this (learner.csv) is marked unstable in the table and
# figure: most cells of the grids stay under 5, and with rewards x 20 a loss of 20 means errors of
# about the worth of reaching the target.
UNSTABLE_Q_LOSS = 20.0

# TrainConfig fields that define a grid (its training sets and protocol) or are set by the
# runner: an override of one would silently change what the experiment measures.
_FIXED_KEYS = {"arch_types", "seeds", "seed_range", "eval_seed_range", "width_scale", "height_scale",
               "evalset", "eval_episodes", "embedder", "name", "runs_dir"}
_BUDGET_KEYS = {"total_steps": "--steps", "max_minutes": "--max-minutes"}


@dataclass(frozen=True)
class Protocol:
    """An experiment's evaluation: ``n`` combinations drawn from ``distribution`` (the
    GeometryDistribution's fields) with ``numpy.random.default_rng(draw_seed)``, kept when the
    look-ahead expert reaches them within ``max_steps`` control steps."""

    name: str
    description: str
    distribution: dict
    n: int = 231  # the paper's seed-count evaluation: 231 reachable combinations
    draw_seed: int = 19
    max_steps: int = 143  # 19 s at 7.5 Hz, the paper's manual reachability limit
    held_out_seeds: bool = False  # the entries' seeds must lie outside every cell's training seeds


@dataclass(frozen=True)
class Cell:
    """One training run of a grid: ``value`` is the seed count or the range percentage (None:
    the random-seed baseline); ``config`` the TrainConfig fields of its training set."""

    name: str
    embedder: str
    value: int | None
    baseline: bool
    training_set: str
    config: dict = field(compare=False)


@dataclass(frozen=True)
class _Spec:
    name: str
    title: str
    protocol: Protocol
    default_values: tuple[int, ...]
    value_name: str
    check_value: Callable[[int], None]
    training_set: Callable[[int | None], tuple[str, dict]]
    has_random_baseline: bool
    x_label: str
    log_x: bool
    paper: dict  # embedder -> [(x, success %, what the paper says)]; "baseline": success %
    base: dict   # TrainConfig fields common to the grid's cells


def _check_count(n: int) -> None:
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= TRAIN_SEED_RANGE[1]:
        raise ValueError(f"a seed count must be an integer in [1, 2**30], got {n!r}")


def _check_percent(p: int) -> None:
    if isinstance(p, bool) or not isinstance(p, int) or not 1 <= p <= 100:
        raise ValueError(f"a range percentage must be an integer in [1, 100], got {p!r}")


def _r(x: float) -> float:
    return round(x, 6)


def _fmt_intervals(pieces) -> str:
    return " + ".join(f"{lo:g}-{hi:g}" for lo, hi in pieces)


def interpolation_intervals(percent: int) -> list[list[float]]:
    """The two ends of 0.7-1.3 that make up ``percent`` % of it (60 -> 0.7-0.88, 1.12-1.3)."""
    _check_percent(percent)
    lo, hi = FULL_RANGE
    w = (hi - lo) * percent / 200.0
    if percent == 100:
        return [[lo, hi]]
    return [[lo, _r(lo + w)], [_r(hi - w), hi]]


def extrapolation_intervals(percent: int) -> list[list[float]]:
    """The middle ``percent`` % of 0.7-1.3 (60 -> 0.82-1.18)."""
    _check_percent(percent)
    lo, hi = FULL_RANGE
    mid, w = (lo + hi) / 2, (hi - lo) * percent / 200.0
    return [[_r(mid - w), _r(mid + w)]]


def _seed_count_set(n: int | None) -> tuple[str, dict]:
    if n is None:
        return ("a new seed every arch from [0, 2^30)", {"seed_range": list(TRAIN_SEED_RANGE)})
    return (f"{n} seed{'s' if n > 1 else ''} [0, {n})", {"seed_range": [0, n]})


def _scale_set(intervals: Callable[[int], list]) -> Callable[[int | None], tuple[str, dict]]:
    def make(p: int | None) -> tuple[str, dict]:
        pieces = intervals(p)
        return (f"{p}%: {_fmt_intervals(pieces)}", {"width_scale": pieces, "height_scale": pieces})
    return make


# Every other of the paper's 10% steps, with its end points: 10% (where the paper gives both
# embedders' figures), 70% and 90% (where it finds each reaching its top) and the full range.
_SCALE_VALUES = (10, 30, 50, 70, 90, 100)
_TYPE_I = {"arch_types": ["I"], "diameter_scale": 1.0, "target_branches": ["lsa", "lcca"]}
_SEED_PROTOCOL = Protocol(
    name="typeI-scale1-heldout",
    description="type I arches at scale 1 from seeds in [2^30, 2^31) (never trained on), targets in "
                "the lsa or the lcca, kept when the look-ahead expert reaches them within 143 steps",
    distribution={"arch_types": ["I"], "seeds": None, "seed_range": list(HELD_OUT_SEED_RANGE),
                  "width_scale": 1.0, "height_scale": 1.0, "diameter_scale": 1.0},
    held_out_seeds=True)
_SCALE_PROTOCOL = Protocol(
    name="typeI-seed13-scale0.7-1.3",
    description="the type I arch of seed 13 with width and height scale each uniform in 0.7-1.3, "
                "targets in the lsa or the lcca, kept when the look-ahead expert reaches them within "
                "143 steps",
    distribution={"arch_types": ["I"], "seeds": [13], "width_scale": list(FULL_RANGE),
                  "height_scale": list(FULL_RANGE), "diameter_scale": 1.0})

SPECS: dict[str, _Spec] = {
    "seed-count": _Spec(
        name="seed-count", title="Training-seed count (type I, scale 1)", protocol=_SEED_PROTOCOL,
        # every other power of two, past the paper's 2048
        default_values=(1, 4, 16, 64, 256, 1024, 4096), value_name="seed count",
        check_value=_check_count, training_set=_seed_count_set, has_random_baseline=True,
        x_label="training seeds", log_x=True,
        paper={"lstm": [(2048, 97.8, "reaches the baseline with 2048 seeds")],
               "ff": [(1024, 97.4, "maximum, with 1024 seeds")], "baseline": 97.8},
        base={**_TYPE_I, "seeds": None, "width_scale": [1.0, 1.0], "height_scale": [1.0, 1.0],
              "eval_seed_range": list(HELD_OUT_SEED_RANGE)}),
    "scale-interpolation": _Spec(
        name="scale-interpolation", title="Scale interpolation (type I, seed 13, both ends of 0.7-1.3)",
        protocol=_SCALE_PROTOCOL, default_values=_SCALE_VALUES, value_name="range percentage",
        check_value=_check_percent, training_set=_scale_set(interpolation_intervals),
        has_random_baseline=False, x_label="training scale range [% of 0.7-1.3], at both ends", log_x=False,
        paper={"lstm": [(10, 76.2, "10% range"), (70, 100.0, "reaches 100% with 70%")],
               "ff": [(10, 59.7, "10% range"), (90, 98.4, "98.4% with 90%")]},
        base={**_TYPE_I, "seeds": [13], "seed_range": None, "eval_seed_range": None}),
    "scale-extrapolation": _Spec(
        name="scale-extrapolation", title="Scale extrapolation (type I, seed 13, the middle of 0.7-1.3)",
        protocol=_SCALE_PROTOCOL, default_values=_SCALE_VALUES, value_name="range percentage",
        check_value=_check_percent, training_set=_scale_set(extrapolation_intervals),
        has_random_baseline=False, x_label="training scale range [% of 0.7-1.3], in the middle", log_x=False,
        paper={"lstm": [(10, 42.3, "10% range"), (90, 100.0, "reaches 100% with 90%")],
               "ff": [(10, 31.9, "10% range"), (90, 97.6, "97.6% with 90%")]},
        base={**_TYPE_I, "seeds": [13], "seed_range": None, "eval_seed_range": None}),
}
EXPERIMENT_NAMES = tuple(SPECS)


def _spec(name: str) -> _Spec:
    if name not in SPECS:
        raise ValueError(f"unknown experiment {name!r}; experiments: {', '.join(EXPERIMENT_NAMES)}")
    return SPECS[name]


_CELL_NAME = re.compile(r"^(?P<embedder>[a-z]+)-(?:seeds(?P<count>\d+)|random|p(?P<percent>\d+))$")


def export_learner_log(tb_dir: Path, out: Path) -> bool:
    """Writes the LEARNER_TAGS scalars of the TensorBoard log in ``tb_dir`` to ``out`` (CSV, one
    row per logged exploration step, the tags without their "train/" prefix); False, writing
    nothing, when there is no log or TensorBoard is not installed."""
    if not Path(tb_dir).is_dir():
        return False
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:
        return False
    acc = EventAccumulator(str(tb_dir), size_guidance={"scalars": 0})
    acc.Reload()
    tags = [t for t in LEARNER_TAGS if t in acc.Tags().get("scalars", [])]
    if not tags:
        return False
    series = {t: {e.step: e.value for e in acc.Scalars(t)} for t in tags}
    steps = sorted(set().union(*series.values()))
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", *(t.split("/", 1)[1] for t in tags)])
        for st in steps:
            w.writerow([st, *(repr(series[t][st]) if st in series[t] else "" for t in tags)])
    return True


def _unstable(row: dict) -> bool:
    loss = row.get("q1_loss_max", "")
    return loss != "" and float(loss) > UNSTABLE_Q_LOSS


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: unreadable JSON ({e})") from None


def _plain_config(d: dict) -> dict:
    """A config dict as it compares across machines: the eval set by its file name."""
    out = {k: v for k, v in d.items() if k not in ("name", "runs_dir")}
    if out.get("evalset"):
        out["evalset"] = Path(out["evalset"]).name
    return json.loads(json.dumps(out))  # tuples -> lists


def config_diff(saved: dict, planned: dict) -> list[str]:
    """Config keys whose values differ (run directory and name aside, eval sets by file name; a
    key a config file lacks, written before the field existed, counts as its default)."""
    defaults = TrainConfig().to_dict()
    a, b = _plain_config({**defaults, **saved}), _plain_config({**defaults, **planned})
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def _override_text(v) -> str:
    """A value as apply_overrides reads it back: strings bare unless they would parse as another
    literal, everything else as JSON."""
    if not isinstance(v, str):
        return json.dumps(v)
    if v.strip().lower() in ("none", "null", "true", "false"):
        return repr(v)
    try:
        ast.literal_eval(v)
    except (ValueError, SyntaxError, TypeError, RecursionError, MemoryError):
        return v
    return repr(v)


class Experiment:
    """A grid of training runs of one experiment (``seed-count``, ``scale-interpolation`` or
    ``scale-extrapolation``; see the module docstring).

    ``values``: the grid's seed counts or range percentages (default: the experiment's);
    ``embedders``: the embedders trained on each; ``steps`` / ``max_minutes``: the per-cell
    budget; ``overrides``: ``key=value`` strings applied to every cell (not the keys that define
    the grid: training sets, eval set, embedder, names); ``evalset``: the eval-set file (default
    ``RESULTS/evalsets/<protocol>.json``).
    """

    def __init__(self, name: str, *, values: Sequence[int] | None = None,
                 embedders: Sequence[str] = ("lstm", "ff"), steps: int = DEFAULT_STEPS,
                 max_minutes: float | None = DEFAULT_MAX_MINUTES, overrides: Sequence[str] = (),
                 runs_dir: str | Path = "runs", results_dir: str | Path = "results",
                 evalset: str | Path | None = None):
        self.spec = _spec(name)
        self.name = name
        values = self.spec.default_values if values is None else tuple(values)
        if not values:
            raise ValueError(f"{name}: values must hold at least one {self.spec.value_name}")
        for v in values:
            self.spec.check_value(v)
        if len(set(values)) != len(values):
            raise ValueError(f"{name}: values repeat: {list(values)}")
        self.values = tuple(sorted(values))
        embedders = (embedders,) if isinstance(embedders, str) else tuple(embedders)
        bad = [e for e in embedders if e not in EMBEDDERS]
        if not embedders or bad or len(set(embedders)) != len(embedders):
            raise ValueError(f"embedders must be distinct names from {list(EMBEDDERS)}, got {list(embedders)}")
        self.embedders = embedders
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 2:
            raise ValueError(f"steps must be an integer >= 2, got {steps!r}")
        if max_minutes is not None and (isinstance(max_minutes, bool) or not isinstance(max_minutes, (int, float))
                                        or not math.isfinite(max_minutes) or max_minutes <= 0):
            raise ValueError(f"max_minutes must be None or a number > 0, got {max_minutes!r}")
        self.steps, self.max_minutes = steps, max_minutes
        if isinstance(overrides, str):
            overrides = [overrides]
        for item in overrides:
            key = str(item).split("=", 1)[0].strip().replace("-", "_")
            if key in _BUDGET_KEYS:
                raise ValueError(f"override {item!r}: set the budget with {_BUDGET_KEYS[key]}")
            if key in _FIXED_KEYS:
                raise ValueError(f"override {item!r}: {key} is set by the experiment (its training sets, "
                                 "eval set and cell names) and cannot be overridden")
        self.overrides = list(overrides)
        self.runs_dir, self.results_dir = Path(runs_dir), Path(results_dir)
        self.evalset_path = Path(evalset) if evalset is not None else \
            self.results_dir / "evalsets" / f"{self.spec.protocol.name}.json"
        self._evalset_len: int | None = None
        self._twins: dict[str, tuple[Experiment, Cell] | None] = {}
        self.cells = [self.cell(e, v) for e in self.embedders for v in self._grid_values()]
        # every cell's config is built once here: bad overrides fail before anything runs
        for c in self.cells:
            self.config(c)

    # ------------------------------------------------------------------ the grid
    def _grid_values(self) -> list[int | None]:
        return [*self.values, *([None] if self.spec.has_random_baseline else [])]

    def cell(self, embedder: str, value: int | None) -> Cell:
        if value is None and not self.spec.has_random_baseline:
            raise ValueError(f"{self.name} has no random-seed baseline cell")
        if value is not None:
            self.spec.check_value(value)
        described, cfg = self.spec.training_set(value)
        if value is None:
            name = f"{embedder}-random"
        elif self.spec.has_random_baseline:
            name = f"{embedder}-seeds{value}"
        else:
            name = f"{embedder}-p{value}"
        baseline = value is None or (not self.spec.has_random_baseline and value == 100)
        return Cell(name, embedder, value, baseline, described, cfg)

    def _cell_from_name(self, name: str) -> Cell | None:
        m = _CELL_NAME.match(name)
        if m is None or m["embedder"] not in EMBEDDERS:
            return None
        try:
            if self.spec.has_random_baseline:
                if m["percent"] is not None:
                    return None
                return self.cell(m["embedder"], None if m["count"] is None else int(m["count"]))
            if m["percent"] is None:
                return None
            return self.cell(m["embedder"], int(m["percent"]))
        except ValueError:
            return None

    def select(self, only: Sequence[str] | None = None) -> list[Cell]:
        """The grid's cells whose names match any of the glob patterns ``only`` (all: None)."""
        if not only:
            return list(self.cells)
        names = [c.name for c in self.cells]
        for pattern in only:
            if not fnmatch.filter(names, pattern):
                raise ValueError(f"--only {pattern!r} matches no cell of {self.name}; cells: {', '.join(names)}")
        return [c for c in self.cells if any(fnmatch.fnmatchcase(c.name, p) for p in only)]

    # ------------------------------------------------------------------ configs
    def eval_episodes(self) -> int:
        """Episodes of the protocol: the eval set's length (its planned size before it exists)."""
        if self._evalset_len is None and self.evalset_path.is_file():
            self._evalset_len = len(self.load_evalset(check=False))
        return self._evalset_len or self.spec.protocol.n

    def config(self, cell: Cell) -> TrainConfig:
        d = dict(PRESETS["quick"])
        d.update(self.spec.base)
        d.update(cell.config)
        d.update(total_steps=self.steps, max_minutes=self.max_minutes, eval_every=max(1, self.steps // 2),
                 eval_max_steps=150, geometry_change_interval=4, steps_per_update=STEPS_PER_UPDATE,
                 max_update_lag=MAX_UPDATE_LAG)
        d.update(embedder=cell.embedder, evalset=str(self.evalset_path), eval_episodes=self.eval_episodes(),
                 runs_dir=str(self.runs_dir / self.name), name=cell.name, preset="quick")
        cfg = TrainConfig(**d).validate()
        return apply_overrides(cfg, self.overrides) if self.overrides else cfg

    # ------------------------------------------------------------------ state
    def run_dir(self, cell: Cell) -> Path:
        return self.runs_dir / self.name / cell.name

    def result_dir(self, cell: Cell) -> Path:
        return self.results_dir / self.name / "cells" / cell.name

    def twin(self, cell: Cell) -> tuple["Experiment", Cell] | None:
        """The same training run in another experiment, or None: the cell of an experiment with
        the same eval set and recipe whose training set is this cell's (the scale experiments'
        full-range cells, p100, which both take as their baseline). A twin that is done makes
        this cell done: its files are copied, nothing is trained twice; a twin run with other
        settings shows in :meth:`differs`, as any cell's own run would."""
        if cell.name in self._twins:
            return self._twins[cell.name]
        found = None
        for other in SPECS.values():
            if other.name == self.name or other.protocol.name != self.spec.protocol.name or cell.value is None \
                    or other.has_random_baseline != self.spec.has_random_baseline:
                continue
            if other.training_set(cell.value)[1] != cell.config:
                continue
            exp = Experiment(other.name, values=[cell.value], embedders=[cell.embedder], steps=self.steps,
                             max_minutes=self.max_minutes, overrides=self.overrides, runs_dir=self.runs_dir,
                             results_dir=self.results_dir, evalset=self.evalset_path)
            if not config_diff(exp.config(exp.cells[0]).to_dict(), self.config(cell).to_dict()):  # same recipe
                found = (exp, exp.cells[0])
                break
        self._twins[cell.name] = found
        return found

    def _file_dirs(self, cell: Cell) -> list[Path]:
        """Where the cell's files may lie, in order: its results, its run, then its twin's."""
        dirs = [self.result_dir(cell), self.run_dir(cell)]
        twin = self.twin(cell)
        if twin is not None:
            dirs += [twin[0].result_dir(twin[1]), twin[0].run_dir(twin[1])]
        return dirs

    def state(self, cell: Cell) -> str:
        """"done" (a summary.json in the results or the run, its own or its twin's),
        "partial" (a run directory without one) or "todo"."""
        if any((d / "summary.json").is_file() for d in self._file_dirs(cell)):
            return "done"
        run = self.run_dir(cell)
        if run.is_dir() and any(run.iterdir()):
            return "partial"
        return "todo"

    def _cell_file(self, cell: Cell, name: str) -> Path | None:
        """The cell's file ``name``: its committed copy in the results, else its run's (then its
        twin's); None if none."""
        for d in self._file_dirs(cell):
            if (d / name).is_file():
                return d / name
        return None

    def _saved_config(self, cell: Cell) -> dict | None:
        path = self._cell_file(cell, "config.json")
        return None if path is None else _read_json(path)

    def differs(self, cell: Cell) -> list[str]:
        """Config keys in which a cell's saved run differs from the grid's current settings."""
        saved = self._saved_config(cell)
        return [] if saved is None else config_diff(saved, self.config(cell).to_dict())

    def _summary(self, cell: Cell) -> dict | None:
        path = self._cell_file(cell, "summary.json")
        return None if path is None else _read_json(path)

    # ------------------------------------------------------------------ eval set
    def load_evalset(self, check: bool = True):
        from endoarch.envs.evalset import as_evalset
        if not self.evalset_path.is_file():
            raise ValueError(f"{self.name}: the eval set {self.evalset_path} does not exist: make it with "
                             f"`endoarch-experiment {self.name} --build-evalset` (the look-ahead expert, "
                             f"seconds to half a minute per draw on one core) or pass --evalset PATH")
        es = as_evalset(str(self.evalset_path))
        self._evalset_len = len(es)
        if check:
            self.check_evalset(es)
        return es

    def check_evalset(self, es) -> None:
        """ValueError unless every entry lies in the protocol's distribution, its targets in the
        cells' target branches, and (seed-count) its seeds outside every cell's training seeds."""
        from endoarch.anatomy import GeometryDistribution
        p = self.spec.protocol
        dist = GeometryDistribution.from_dict(dict(p.distribution))
        cfgs = [self.config(c) for c in self.cells]
        where = f"eval set {self.evalset_path}"
        for i, e in enumerate(es):
            g = e.geometry
            if g["arch_type"] not in dist.arch_types:
                raise ValueError(f"{where} entry {i}: arch type {g['arch_type']!r}, the protocol has "
                                 f"{list(dist.arch_types)}")
            seed = int(g["seed"])
            if (dist.seeds is not None and seed not in dist.seeds) or \
                    (dist.seeds is None and not dist.seed_range[0] <= seed < dist.seed_range[1]):
                raise ValueError(f"{where} entry {i}: seed {seed} is outside the protocol's seeds "
                                 f"({list(dist.seeds) if dist.seeds else list(dist.seed_range)})")
            for key in ("width_scale", "height_scale", "diameter_scale"):
                v = float(g.get(key, 1.0))
                if not any(lo - 1e-9 <= v <= hi + 1e-9 for lo, hi in getattr(dist, key)):
                    raise ValueError(f"{where} entry {i}: {key} {v:g} is outside the protocol's "
                                     f"{_fmt_intervals(getattr(dist, key))}")
            for cfg in cfgs:
                if cfg.target_branches is not None and e.target_branch not in cfg.target_branches:
                    raise ValueError(f"{where} entry {i}: target branch {e.target_branch!r} is not among "
                                     f"the cells' target branches {cfg.target_branches}")
                if abs(float(g.get("diameter_scale", 1.0)) - cfg.diameter_scale) > 1e-9:
                    raise ValueError(f"{where} entry {i}: diameter scale {g.get('diameter_scale', 1.0)} "
                                     f"differs from the cells' {cfg.diameter_scale}")
                if p.held_out_seeds:
                    lo, hi = cfg.seed_range or [0, 2**31]
                    if (cfg.seeds is not None and seed in cfg.seeds) or (cfg.seeds is None and lo <= seed < hi):
                        raise ValueError(f"{where} entry {i}: seed {seed} is among the training seeds of "
                                         f"cell {cfg.name} ({cfg.seeds if cfg.seeds is not None else [lo, hi]})")

    def build_evalset(self, workers: int = 1, progress: bool = True):
        """Makes the protocol's eval set with the look-ahead expert and saves it (refuses to
        overwrite one)."""
        if self.evalset_path.exists():
            raise ValueError(f"{self.evalset_path} exists already (delete it to make it anew)")
        from endoarch.anatomy import GeometryDistribution
        from endoarch.control import make_evalset
        p = self.spec.protocol
        cfg = self.config(self.cells[0])
        es = make_evalset(GeometryDistribution.from_dict(dict(p.distribution)), p.n, p.draw_seed,
                          max_steps=p.max_steps, progress=progress, target_branches=cfg.target_branches,
                          env_kwargs={"max_insertion_force": cfg.max_insertion_force, "friction": cfg.friction},
                          expert="lookahead", workers=workers)
        es.metadata["protocol"] = p.name
        self.check_evalset(es)
        self.evalset_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.evalset_path.with_name(self.evalset_path.name + ".tmp")
        es.save(tmp)
        tmp.replace(self.evalset_path)
        self._evalset_len = len(es)
        return es

    # ------------------------------------------------------------------ running
    def run(self, cells: Sequence[Cell] | None = None, progress: bool = True, log=print) -> list[tuple[str, str]]:
        """Trains the given cells (default: all) that are not done, one after the other; returns
        (cell, outcome) for each: "done" (already), "ran", "resumed" or "failed: ..." (a failed
        cell is reported and the grid goes on). Table and figure are rebuilt after each cell."""
        from .train import train
        cells = list(self.cells if cells is None else cells)
        outcomes = []
        if any(self.state(c) != "done" for c in cells):
            self.load_evalset(check=True)
        for c in cells:
            state = self.state(c)
            if state == "done":
                twin = self.twin(c)
                if twin is not None and not (self.result_dir(c) / "summary.json").is_file():
                    self._copy_small_files(c)
                    self.collect()
                    log(f"[{self.name}] {c.name}: done as {twin[0].name}'s {twin[1].name}, its files copied")
                else:
                    log(f"[{self.name}] {c.name}: done, skipped")
                outcomes.append((c.name, "done"))
                continue
            cfg = self.config(c)
            run = self.run_dir(c)
            try:
                if state == "partial" and (run / "last.pt").exists():
                    saved = self._saved_config(c)
                    diff = config_diff(saved, cfg.to_dict()) if saved is not None else []
                    if diff:
                        raise ValueError(f"{run} was started with other settings ({', '.join(diff)}): "
                                         "delete it, or run with the settings it started with")
                    log(f"[{self.name}] {c.name}: resuming {run}")
                    summary = train(cfg, resume=run, progress=progress)
                    outcome = "resumed"
                else:
                    if run.is_dir():  # killed before its first checkpoint: nothing to resume
                        log(f"[{self.name}] {c.name}: {run} has no checkpoint, starting it over")
                        shutil.rmtree(run)
                    log(f"[{self.name}] {c.name}: training ({c.training_set}, {cfg.total_steps} steps)")
                    summary = train(cfg, progress=progress)
                    outcome = "ran"
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # one broken cell does not end the grid
                msg = str(e).splitlines()[0] if str(e) else type(e).__name__
                log(f"[{self.name}] {c.name}: FAILED: {type(e).__name__}: {msg}")
                outcomes.append((c.name, f"failed: {type(e).__name__}: {msg}"))
                continue
            fe = summary["final_eval"]
            log(f"[{self.name}] {c.name}: success {100 * fe['success']:.1f}% over {fe['eval_episodes']} "
                f"episodes after {summary['env_steps']} steps in {summary['wall_s'] / 60:.1f} min")
            self._copy_small_files(c)
            self.collect()
            outcomes.append((c.name, outcome))
        return outcomes

    def _copy_small_files(self, cell: Cell) -> None:
        """Copies the cell's small files from its run (or its twin's run or results) into its results."""
        dst = self.result_dir(cell)
        src = next((d for d in self._file_dirs(cell)[1:] if (d / "summary.json").is_file()), None)
        if src is None or src.resolve() == dst.resolve():
            return
        dst.mkdir(parents=True, exist_ok=True)
        for f in SMALL_FILES:
            if (src / f).is_file():
                shutil.copy2(src / f, dst / f)
        if not export_learner_log(src / "tb", dst / "learner.csv") and (src / "learner.csv").is_file():
            shutil.copy2(src / "learner.csv", dst / "learner.csv")

    # ------------------------------------------------------------------ collecting
    def finished_cells(self) -> list[Cell]:
        """The grid's done cells, then done cells of this experiment found on disk outside it
        (another --values or --embedders)."""
        cells = [c for c in self.cells if self.state(c) == "done"]
        seen = {c.name for c in self.cells}
        found = set()
        for root in (self.results_dir / self.name / "cells", self.runs_dir / self.name):
            if root.is_dir():
                found |= {d.name for d in root.iterdir() if (d / "summary.json").is_file()}
        for name in sorted(found - seen):
            c = self._cell_from_name(name)
            if c is not None:
                cells.append(c)
        return cells

    def _earlier_evals(self, cell: Cell, final_steps: int) -> list[float]:
        """Success of the cell's evaluations before its final one (eval.csv), in order."""
        path = self._cell_file(cell, "eval.csv")
        if path is None:
            return []
        with open(path, newline="") as f:
            return [float(r["success"]) for r in csv.DictReader(f) if int(r["env_steps"]) < final_steps]

    def _q1_loss_max(self, cell: Cell) -> float | str:
        """The largest Q1 loss in the cell's learner.csv ("" without one)."""
        path = self._cell_file(cell, "learner.csv")
        if path is None:
            return ""
        with open(path, newline="") as f:
            losses = [float(r["q1_loss"]) for r in csv.DictReader(f) if r.get("q1_loss")]
        return max(losses) if losses else ""

    def row(self, cell: Cell) -> dict[str, Any]:
        """A table row from the cell's summary.json (its final evaluation, and its success per
        target branch under ``success_<branch>``), with the success of its evaluation halfway
        (eval.csv; empty if it had none) and its critic's largest Q1 loss (learner.csv; empty
        without one)."""
        s = self._summary(cell)
        if s is None:
            raise ValueError(f"{self.name}: cell {cell.name} has no summary.json")
        fe = s["final_eval"]
        n = int(fe["eval_episodes"])
        k = int(round(float(fe["success"]) * n))
        lo, hi = wilson_interval(k, n)
        earlier = self._earlier_evals(cell, int(s["env_steps"]))
        return {"cell": cell.name, "embedder": cell.embedder, "training_set": cell.training_set,
                "value": "" if cell.value is None else cell.value, "baseline": cell.baseline,
                "success": float(fe["success"]), "ci95_lo": lo, "ci95_hi": hi, "successes": k,
                "halfway_success": earlier[-1] if earlier else "", "q1_loss_max": self._q1_loss_max(cell),
                "eval_episodes": n, "env_steps": int(s["env_steps"]), "train_episodes": int(s["episodes"]),
                "updates": int(s["updates"]), "hours": round(float(s["wall_s"]) / 3600.0, 3),
                "stop_reason": s.get("stop_reason", ""),
                **{f"success_{b}": float(v["success"]) for b, v in sorted(fe.get("per_branch", {}).items())}}

    def collect(self) -> list[dict]:
        """Copies finished cells' small files into the results, writes table.csv, table.md,
        figure.png (and best.pt of the best cell); returns the table's rows."""
        cells = self.finished_cells()
        for c in cells:
            self._copy_small_files(c)
        rows = [self.row(c) for c in cells]
        out = self.results_dir / self.name
        out.mkdir(parents=True, exist_ok=True)
        fields = ["cell", "embedder", "training_set", "value", "baseline", "success", "ci95_lo", "ci95_hi",
                  "successes", "halfway_success", "q1_loss_max", "eval_episodes", "env_steps", "train_episodes",
                  "updates", "hours", "stop_reason"]
        fields += sorted({k for r in rows for k in r if k.startswith("success_")})
        with open(out / "table.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields, restval="")
            w.writeheader()
            w.writerows(rows)
        (out / "table.md").write_text(self._markdown(cells, rows))
        self.plot(rows, out / "figure.png")
        self._keep_best(cells, rows)
        return rows

    def _keep_best(self, cells: list[Cell], rows: list[dict]) -> None:
        if not rows:
            return
        best = max(range(len(rows)), key=lambda i: (rows[i]["success"], -i))
        runs = [self.run_dir(cells[best])]  # its run, else its twin's run
        twin = self.twin(cells[best])
        if twin is not None:
            runs.append(twin[0].run_dir(twin[1]))
        src = next((d / "best.pt" for d in runs if (d / "best.pt").is_file()), runs[0] / "best.pt")
        out = self.results_dir / self.name
        if not src.is_file() or src.stat().st_size > BEST_MAX_BYTES:
            return
        shutil.copy2(src, out / "best.pt")
        (out / "best.json").write_text(json.dumps({"cell": rows[best]["cell"],
                                                   "final_success": rows[best]["success"],
                                                   "note": "best.pt is that cell's best periodic evaluation's "
                                                           "policy"}, indent=2) + "\n")

    def _markdown(self, cells: list[Cell], rows: list[dict]) -> str:
        p = self.spec.protocol
        lines = [f"# {self.spec.title}", "",
                 f"Evaluation: the {self.eval_episodes()} entries of `{self.evalset_path.name}` ({p.description}), "
                 "150-step episodes; the final evaluation of each cell, with its 95% Wilson interval, and "
                 "the success of its evaluation halfway. Each cell's learner.csv holds its critic's losses; "
                 f"the table gives the largest Q1 loss, marked unstable above {UNSTABLE_Q_LOSS:g}.",
                 f"Budget per cell: {self.steps} exploration steps (training capped at "
                 f"{self.max_minutes if self.max_minutes is not None else 'no'} minutes), the quick preset's "
                 f"recipe with one update per {STEPS_PER_UPDATE:g} steps (exploration waits for the learner), "
                 "each training arch kept for 4 episodes" +
                 (f"; overrides: {' '.join(self.overrides)}" if self.overrides else "") + ".", "",
                 "| cell | embedder | training set | success (95% interval) | reached / episodes | per branch | "
                 "halfway | max Q1 loss | steps | training episodes | updates | hours | stop |",
                 "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            base = " (baseline)" if r["baseline"] else ""
            half = "-" if r["halfway_success"] == "" else f"{100 * r['halfway_success']:.1f}%"
            loss = "-" if r["q1_loss_max"] == "" else f"{r['q1_loss_max']:.3g}" + (
                " (unstable)" if _unstable(r) else "")
            branches = " / ".join(f"{k[len('success_'):]} {100 * v:.0f}%" for k, v in r.items()
                                  if k.startswith("success_")) or "-"
            lines.append(f"| {r['cell']} | {r['embedder']} | {r['training_set']}{base} | "
                         f"{100 * r['success']:.1f}% ({100 * r['ci95_lo']:.1f}-{100 * r['ci95_hi']:.1f}%) | "
                         f"{r['successes']} / {r['eval_episodes']} | {branches} | {half} | {loss} | {r['env_steps']} | "
                         f"{r['train_episodes']} | {r['updates']} | {r['hours']:.3f} | {r['stop_reason']} |")
        differs = [(c.name, self.differs(c)) for c in cells if c in self.cells]
        differs = [(n, d) for n, d in differs if d]
        if differs:
            lines += ["", "Cells run with settings other than the grid's current ones: " +
                      "; ".join(f"{n} ({', '.join(d)})" for n, d in differs) + "."]
        shared = [(c.name, t[0].name) for c in cells if (t := self.twin(c)) is not None]
        if shared:
            lines += ["", "The same runs as another experiment's cells of that name (the same training set and "
                      "settings, trained once): " + "; ".join(f"{n} ({o})" for n, o in shared) + "."]
        todo = [c.name for c in self.cells if self.state(c) != "done"]
        if todo:
            lines += ["", f"Not finished yet ({len(todo)} of {len(self.cells)}): {', '.join(todo)}."]
        refs = []
        for emb in ("lstm", "ff"):
            refs += [f"{emb} {y:g}% at {x:g} ({what})" for x, y, what in self.spec.paper.get(emb, [])]
        if "baseline" in self.spec.paper:
            refs.append(f"random-seed baseline {self.spec.paper['baseline']:g}%")
        lines += ["", "The paper (figures stated in its text): " + "; ".join(refs) + "."]
        return "\n".join(lines) + "\n"

    def plot(self, rows: list[dict], out) -> Path:
        """Success against the training set, one line per embedder with its shaded 95%
        interval and its halfway evaluations as dashes, the baseline as a horizontal band, the
        paper's stated figures as markers."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(9.0, 4.4))
        colors = {"lstm": "C0", "ff": "C1", "none": "C2"}
        # Embedders side by side at each x (a few percent apart), so that equal results and their
        # interval bars stay apart.
        dodge = {"lstm": -1, "ff": 1, "none": 0}
        for emb in [e for e in EMBEDDERS if any(r["embedder"] == e for r in rows)]:
            color = colors[emb]
            pts = sorted((r for r in rows if r["embedder"] == emb and r["value"] != ""), key=lambda r: r["value"])
            if pts:
                x = [r["value"] * 1.04 ** dodge[emb] if self.spec.log_x else r["value"] + 0.8 * dodge[emb]
                     for r in pts]
                y = [100 * r["success"] for r in pts]
                lo, hi = [100 * r["ci95_lo"] for r in pts], [100 * r["ci95_hi"] for r in pts]
                ax.errorbar(x, y, yerr=[[v - a for v, a in zip(y, lo)], [b - v for v, b in zip(y, hi)]], fmt="o-",
                            color=color, capsize=3, label=f"{emb} (95% interval)")
                ax.fill_between(x, lo, hi, color=color, alpha=0.15, lw=0)
                half = [(xi, 100 * r["halfway_success"]) for xi, r in zip(x, pts) if r.get("halfway_success", "") != ""]
                if half:  # where a cell ended far from its halfway evaluation, this shows it
                    ax.plot(*zip(*half), "_", color=color, ms=10, mew=1.5, label=f"{emb} halfway")
                bad = [(xi, yi) for xi, yi, r in zip(x, y, pts) if _unstable(r)]
                if bad:
                    ax.plot(*zip(*bad), "o", mfc="none", mec="red", ms=13, mew=1.5,
                            label=f"{emb}: critic unstable (Q1 loss > {UNSTABLE_Q_LOSS:g})")
            for r in rows:
                if r["embedder"] == emb and r["baseline"]:
                    what = "random seed" if r["value"] == "" else "full range"
                    ax.axhspan(100 * r["ci95_lo"], 100 * r["ci95_hi"], color=color, alpha=0.1, lw=0)
                    ax.axhline(100 * r["success"], color=color, ls="--", lw=1,
                               label=f"{emb} baseline ({what}) {100 * r['success']:.1f}%")
        for emb, refs in self.spec.paper.items():
            if emb == "baseline":
                ax.axhline(refs, color="0.4", ls=":", lw=1, label=f"paper: random-seed baseline {refs:g}%")
                continue
            ax.plot([x for x, _, _ in refs], [y for _, y, _ in refs], "D", mfc="none",
                    color=colors.get(emb, "k"), ms=7, label=f"paper: {emb}")
        if self.spec.log_x:
            ax.set_xscale("log", base=2)
            ticks = sorted({*self.values, *(x for e in ("lstm", "ff") for x, _, _ in self.spec.paper.get(e, []))})
            ax.set_xticks(ticks)
            ax.set_xticklabels([str(t) for t in ticks], fontsize=8)
        else:
            ax.set_xlim(0, 105)
            ax.set_xticks(range(0, 101, 10))
        ax.set_ylim(-2, 102)
        ax.set_xlabel(self.spec.x_label)
        ax.set_ylabel("success rate [%]")
        ax.set_title(f"{self.spec.title}\n{self.eval_episodes()} evaluation episodes, "
                     f"{self.steps} steps per cell", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
        fig.tight_layout()
        out = Path(out)
        fig.savefig(out, dpi=110)
        plt.close(fig)
        return out

    # ------------------------------------------------------------------ showing
    def listing(self) -> str:
        """The grid, one line per cell with its state (and final success where done)."""
        lines = [f"{self.name}: {len(self.cells)} cells, {self.steps} steps each; eval set "
                 f"{self.evalset_path} ({'present' if self.evalset_path.is_file() else 'missing'})",
                 f"{'cell':<16} {'state':<8} {'training set':<44} result"]
        for c in self.cells:
            state = self.state(c)
            result = ""
            if state == "done":
                r = self.row(c)
                result = (f"{100 * r['success']:.1f}% ({100 * r['ci95_lo']:.1f}-{100 * r['ci95_hi']:.1f}%) "
                          f"{r['env_steps']} steps {r['hours']:.2f} h")
                d = self.differs(c)
                if d:
                    result += f" [settings differ: {', '.join(d)}]"
                twin = self.twin(c)
                if twin is not None:
                    result += f" [shared with {twin[0].name}]"
            lines.append(f"{c.name:<16} {state:<8} {c.training_set:<44} {result}")
        return "\n".join(lines)

    def dry_run(self, cells: Sequence[Cell] | None = None) -> str:
        """Each cell's config as the endoarch-train command that runs it (the keys that differ
        from the quick preset)."""
        quick = TrainConfig(**PRESETS["quick"], preset="quick").to_dict()
        out = []
        for c in (self.cells if cells is None else cells):
            d = self.config(c).to_dict()
            items = [f"{k}={_override_text(v)}" for k, v in d.items() if v != quick.get(k) and k != "preset"]
            out.append(f"# {c.name} ({self.state(c)}): {c.training_set}\n"
                       f"endoarch-train --config quick " + " ".join(shlex.quote(i) for i in items))
        return "\n".join(out)


__all__ = ["Cell", "EXPERIMENT_NAMES", "Experiment", "Protocol", "SPECS", "config_diff",
           "extrapolation_intervals", "interpolation_intervals"]
