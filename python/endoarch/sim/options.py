"""The simulation's options in millimetres: the one Python face of the core's
``SimulationOptions`` (with its ``ContactParams`` and ``NewtonOptions``).

The fields have the core's names and nesting (``options.contact.friction``,
``options.newton.step_tolerance``); lengths are in mm and speeds in mm/s where the core has m and
m/s, everything else in the core's units (N, N/m, 1/s, rad, rad/s). The defaults are not restated
here: each is read from the core's struct initialisers (cpp/include/endoarch/simulation.hpp,
contact.hpp, rod_system.hpp) when this module is imported, and :func:`to_core` is the one
conversion to the core's SI object. The core validates the values (a ValueError naming the field
and its value in SI units); :func:`to_core` checks the types.

:meth:`SimulationOptions.updated` takes the fields by their own names, wherever they are nested
(``updated(friction=0.2, step_tolerance=1e-6, substeps=4)``): every name is unique across the
three classes. That is how ``Simulation(..., friction=0.2)`` and the environment's
``sim_options={"friction": 0.2}`` reach the nested fields.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from endoarch import _core
from endoarch.sim.vessel import MM

_CORE = _core.SimulationOptions()  # the core's defaults


def _si(value: float, unit: float = 1.0):
    """A field whose default is the core's ``value`` (SI) in this face's units: ``unit`` is the
    SI size of one of them (``MM`` for mm and mm/s)."""
    return field(default=value / unit if unit != 1.0 else value, metadata={"unit": unit})


@dataclass
class ContactParams:
    """Wall contact: an augmented-Lagrangian penalty with Coulomb friction."""

    friction: float = _si(_CORE.contact.friction)
    """Coulomb coefficient."""
    normal_stiffness: float = _si(_CORE.contact.normal_stiffness)
    """Penalty k_n of the augmented Lagrangian, N/m; the multiplier update carries the accuracy,
    so a softer value mostly makes Newton cheaper."""
    tangential_stiffness: float = _si(_CORE.contact.tangential_stiffness)
    """k_t, N/m (elastic slip in stick = f_t / k_t)."""
    alarm_distance: float = _si(_CORE.contact.alarm_distance, MM)
    """mm: points farther from the wall than this (plus the motion bound) skip the potential."""
    curvature_range: float = _si(_CORE.contact.curvature_range, MM)
    """mm: each substep expands the wall to second order (with its curvature) for collision points
    within this of it; 0 keeps tangent planes only, for comparison (it takes about twice the Newton
    iterations in an arch: ``bench/step_timing.py --no-wall-curvature``)."""


@dataclass
class NewtonOptions:
    """The Newton solver of each substep."""

    max_iterations: int = _si(_CORE.newton.max_iterations)
    """Newton iterations per solve before the substep counts as failed (and is bisected)."""
    step_tolerance: float = _si(_CORE.newton.step_tolerance)
    """Converged when the Newton step is below this: positions relative to the wire length,
    rotations in rad."""
    max_backtracks: int = _si(_CORE.newton.max_backtracks)
    """Line search halvings per iteration."""
    update_followed_contacts: bool = _si(_CORE.newton.update_followed_contacts)
    """Points re-linearised within a solve update their own terms (False: a full re-assembly, the
    same up to round-off)."""


@dataclass
class SimulationOptions:
    """Everything a :class:`~endoarch.sim.Simulation` is configured with, in mm (see the module)."""

    substeps: int = _si(_CORE.substeps)
    """Substeps per control step."""
    max_translation_speed: float = _si(_CORE.max_translation_speed, MM)
    """mm/s; commanded speeds are clipped to +-."""
    max_rotation_speed: float = _si(_CORE.max_rotation_speed)
    """rad/s; commanded speeds are clipped to +-."""
    tip_element_length: float = _si(_CORE.tip_element_length, MM)
    """mm, mechanical elements in the tip arc."""
    shaft_element_length: float = _si(_CORE.shaft_element_length, MM)
    """mm, mechanical elements on the shaft."""
    tip_point_spacing: float = _si(_CORE.tip_point_spacing, MM)
    """mm, collision points within tip_point_length of the tip."""
    tip_point_length: float = _si(_CORE.tip_point_length, MM)
    """mm."""
    shaft_point_spacing: float = _si(_CORE.shaft_point_spacing, MM)
    """mm, collision points elsewhere."""
    damping_rate: float = _si(_CORE.damping_rate)
    """1/s, viscous drag (blood)."""
    contact: ContactParams = field(default_factory=ContactParams)
    newton: NewtonOptions = field(default_factory=NewtonOptions)
    max_bisections: int = _si(_CORE.max_bisections)
    """A substep whose Newton solve fails is retried as two halves, down to 2^-max_bisections of it."""
    snap_damping_rate: float = _si(_CORE.snap_damping_rate)
    """1/s: a substep whose solve fails even at the smallest bisection (a buckled or twisted wire
    that snaps, with no equilibrium near its start) is retried with the drag raised to this rate,
    then 10x and 100x it, so the snap proceeds over several substeps instead of failing
    (``step()["damped_substeps"]`` counts them); 0 turns it off. The hold below comes after it."""
    hold_when_stuck: bool = _si(_CORE.hold_when_stuck)
    """A substep that still fails (a tip jammed against the wall that the push would drive through
    it) is redone holding the inserted length, then the rotation too, and the step goes on
    (``step()["held_substeps"]`` counts them); False: the step fails at once."""
    patient_iterations: int = _si(_CORE.patient_iterations)
    """The last try of a substep that failed all of the above: redone from its start allowing this
    many Newton iterations per solve (a wire wound up with a hundred contacts switching between
    stick and slip converges only linearly, whatever the step length); ``step()["patient_substeps"]``
    counts them. 0 (or at most ``newton.max_iterations``) turns it off."""
    kinematic_twist: bool = _si(_CORE.kinematic_twist)
    """False: rotation reaches the deployed wire through its torsional stiffness; True: the
    reference simulator's rotation model (all rest frames turned at once)."""
    max_insertion_force: float = _si(_CORE.max_insertion_force)
    """N: a substep whose advance would compress the wire at the insertion point beyond it is
    redone without advancing (the wire slips in the operator's hand); 0 = no limit."""

    def option(self, name: str) -> Any:
        """The value of the field ``name`` wherever it is nested (``option("friction")``)."""
        if name not in _OWNER:
            raise TypeError(f"unknown simulation option {name!r}; options: {sorted(_OWNER)}")
        return getattr(self if _OWNER[name] is None else getattr(self, _OWNER[name]), name)

    def updated(self, **changes: Any) -> "SimulationOptions":
        """A copy with ``changes`` applied, each by its field's name wherever it is nested
        (``friction=0.2`` sets ``contact.friction``); ``contact=`` / ``newton=`` take a whole
        :class:`ContactParams` / :class:`NewtonOptions` or a dict of its fields. TypeError for a
        name that is none of them."""
        out = dataclasses.replace(self, contact=dataclasses.replace(self.contact),
                                  newton=dataclasses.replace(self.newton))
        for name, value in changes.items():
            if name in _NESTED:
                kind = _NESTED[name]
                if isinstance(value, dict):
                    value = dataclasses.replace(getattr(out, name), **_known(kind, value, name))
                elif not isinstance(value, kind):
                    raise TypeError(f"{name} must be a {kind.__name__} or a dict of its fields, got {value!r}")
                setattr(out, name, value)
            elif name in _OWNER:
                setattr(out if _OWNER[name] is None else getattr(out, _OWNER[name]), name, value)
            else:
                raise TypeError(f"unknown simulation option {name!r}; options: {sorted(_OWNER)}")
        return out


_NESTED = {"contact": ContactParams, "newton": NewtonOptions}
# Each leaf option's name -> the nested field holding it (None: SimulationOptions itself).
_OWNER: dict[str, str | None] = {f.name: None for f in dataclasses.fields(SimulationOptions) if f.name not in _NESTED}
for _where, _kind in _NESTED.items():
    for _f in dataclasses.fields(_kind):
        assert _f.name not in _OWNER, f"option name {_f.name} is not unique"
        _OWNER[_f.name] = _where


def _known(kind, values: dict, where: str) -> dict:
    names = {f.name for f in dataclasses.fields(kind)}
    unknown = set(values) - names
    if unknown:
        raise TypeError(f"unknown {where} options {sorted(unknown, key=repr)}; {where} options: {sorted(names)}")
    return values


def _checked(value, kind: str, name: str):
    """``value`` as the Python type of a field of type ``kind``, or a TypeError naming ``name``."""
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{name} must be True or False, got {value!r}")
        return bool(value)
    if kind == "int":
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"{name} must be an integer, got {value!r}")
        if not -(2**31) <= value < 2**31:  # a C int in the core
            raise ValueError(f"{name} must be an integer within a C int's range, got {value!r}")
        return int(value)
    return real_number(value, name)


def real_number(value, name: str) -> float:
    """A real scalar (int or float, numpy ones included; not bool, str or an array) as a float,
    or a TypeError naming ``name``."""
    a = None if isinstance(value, (str, bytes)) else np.asarray(value)
    if a is None or a.ndim != 0 or a.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a real number, got {value!r}")
    return float(a)


def to_core(options: SimulationOptions) -> _core.SimulationOptions:
    """The core's SI options for ``options`` (validated there: ValueError naming a bad field)."""
    if not isinstance(options, SimulationOptions):
        raise TypeError(f"options must be an endoarch.sim.SimulationOptions, got {type(options).__name__}")
    core = _core.SimulationOptions()

    def fill(obj, target, prefix: str) -> None:
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if f.name in _NESTED and obj is options:
                if not isinstance(value, _NESTED[f.name]):
                    raise TypeError(f"{f.name} must be a {_NESTED[f.name].__name__}, got {value!r}")
                fill(value, getattr(target, f.name), f"{f.name}.")
                continue
            value = _checked(value, str(f.type), prefix + f.name)
            setattr(target, f.name, value * f.metadata["unit"] if f.metadata["unit"] != 1.0 else value)

    fill(options, core, "")
    core.validate()
    return core
