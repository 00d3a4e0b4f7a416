"""Range checks of the settings dataclasses: one table of bounds per class, checked by one helper.

Every config dataclass (the planner's, the scenario's, the learner's, the end-to-end baseline's and the
classes nested in them) registers a table ``{field: Bound}`` with :func:`register`; its ``__post_init__`` (or
its section's validator) calls :func:`check_fields` with the dotted name of its section. The helper walks
the fields: a nested dataclass is checked with its own table under ``section.field``; a number without an
entry in the table must still be finite (NaN and +-inf never pass); a field with an entry must satisfy it.
The first violation raises a one-line :class:`~tendency.errors.ConfigError` naming the dotted setting, the
value and what is allowed. Rules that involve more than one field stay with their class (or, when they
involve two sections, in :mod:`tendency.resolve`).
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from tendency.errors import ConfigError
from tendency.geometry import VehicleGeometry
from tendency.prediction.idm import IdmParams


@dataclass(frozen=True)
class Bound:
    """What one numeric setting may be. Open bounds ``gt``/``lt``, closed ``ge``/``le`` (None: none).

    ``integer``: an integer (not a float, not a bool). ``optional``: null (None) is allowed too (``null_means``
    says what it stands for). ``pair``: two numbers ``low <= high``, each within the bounds. ``items``: a
    non-empty list of numbers, each within the bounds (``allow_empty``: the empty list too).
    """

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    integer: bool = False
    optional: bool = False
    pair: bool = False
    items: bool = False
    allow_empty: bool = False
    unit: str = ""
    null_means: str = ""

    def describe(self) -> str:
        """What is allowed, in words: ``a finite number > 0 [m]``."""
        kind = "an integer" if self.integer else "a finite number"
        limits = [f"{op} {_num(v)}" for op, v in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le))
                  if v is not None]
        if len(limits) == 2 and self.gt is None and self.lt is None:
            span = f"in [{_num(self.ge)}, {_num(self.le)}]"
        elif len(limits) == 2:
            left = f"({_num(self.gt)}" if self.gt is not None else f"[{_num(self.ge)}"
            right = f"{_num(self.lt)})" if self.lt is not None else f"{_num(self.le)}]"
            span = f"in {left}, {right}"
        else:
            span = " ".join(limits)
        one = f"{kind} {span}".rstrip()
        if self.pair:
            each = f", each {span}" if span else ""
            one = f"2 {'integers' if self.integer else 'finite numbers'} [low, high], low <= high{each}"
        elif self.items:
            size = "a" if self.allow_empty else "a non-empty"
            one = f"{size} list of {'integers' if self.integer else 'finite numbers'} {span}".rstrip()
        unit = f" [{self.unit}]" if self.unit else ""
        null = f", or null ({self.null_means})" if self.optional and self.null_means else (
            ", or null" if self.optional else "")
        return f"{one}{unit}{null}"

    def admits(self, value: Any) -> bool:
        """Whether ``value`` satisfies the bound."""
        if value is None:
            return self.optional
        if self.pair or self.items:
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
                return False
            if self.pair and len(value) != 2 or not value and not self.allow_empty:
                return False
            if not all(self._one(v) for v in value):
                return False
            return not self.pair or value[0] <= value[1]
        return self._one(value)

    def _one(self, v: Any) -> bool:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            return False
        if self.integer and not isinstance(v, numbers.Integral):
            return False
        if not math.isfinite(v):
            return False
        return ((self.gt is None or v > self.gt) and (self.ge is None or v >= self.ge)
                and (self.lt is None or v < self.lt) and (self.le is None or v <= self.le))


def _num(v: float | None) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


# The common bounds, by meaning.
def positive(unit: str = "", **kw: Any) -> Bound:
    """> 0: a time step, a divisor, a distance or a rate that must exist."""
    return Bound(gt=0, unit=unit, **kw)


def non_negative(unit: str = "", **kw: Any) -> Bound:
    """>= 0: a margin, a weight or a gap that may be zero."""
    return Bound(ge=0, unit=unit, **kw)


def finite(unit: str = "", **kw: Any) -> Bound:
    """Any finite number (a signed weight)."""
    return Bound(unit=unit, **kw)


def count(low: int, high: int, unit: str = "", **kw: Any) -> Bound:
    """An integer in [low, high]: the upper bound keeps what is allocated from it within memory."""
    return Bound(ge=low, le=high, integer=True, unit=unit, **kw)


_TABLES: dict[type, Mapping[str, Bound]] = {}


def register(cls: type, table: Mapping[str, Bound]) -> None:
    """Give dataclass ``cls`` its table of bounds (a field name not in ``cls`` is a programming error)."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise TypeError(f"bounds of {cls.__name__}: no field {unknown[0]!r}")
    _TABLES[cls] = dict(table)


def table(cls: type) -> Mapping[str, Bound]:
    """The bounds registered for ``cls`` (empty: only the finite-number rule applies)."""
    return _TABLES.get(cls, {})


def registered() -> tuple[type, ...]:
    """Every dataclass with a table of bounds."""
    return tuple(_TABLES)


def fail(key: str, value: Any, why: str) -> ConfigError:
    """The one-line error of a setting: ``config key 'planner.dt' = inf: must be a finite number > 0 [s]``."""
    return ConfigError(f"config key '{key}' = {_show(value)}: {why}")


def _show(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value)


def check_fields(obj: Any, where: str) -> None:
    """Check every field of dataclass ``obj`` (and of the dataclasses nested in it) against its table;
    ``where`` is the dotted name of ``obj``'s section (``planner``, ``scenario``, ``sac``...)."""
    bounds = table(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{where}.{f.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_fields(value, key)
            continue
        bound = bounds.get(f.name)
        if bound is not None:
            if not bound.admits(value):
                raise fail(key, value, f"must be {bound.describe()}")
        elif _has_non_finite(value):
            raise fail(key, value, "must be a finite number")


def _has_non_finite(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, numbers.Real):
        return not math.isfinite(value)
    if isinstance(value, (list, tuple)):
        return any(_has_non_finite(v) for v in value)
    return False


def _register_leaf_classes() -> None:
    """Bounds of the shared leaf classes (the vehicle's box, the IDM parameters), which have no module of
    settings of their own."""
    register(VehicleGeometry, {
        "length": Bound(gt=0, le=30, unit="m"),
        "width": Bound(gt=0, le=5, unit="m"),
        "wheelbase": Bound(gt=0, le=30, unit="m"),
    })
    register(IdmParams, {
        "time_headway": non_negative("s"),
        "max_accel": positive("m/s^2"),
        "exponent": positive(),
        "comfort_decel": positive("m/s^2"),
        "min_gap": non_negative("m"),
    })


def check_vehicle(geometry: Any, where: str) -> None:
    """The cross-field rule of a vehicle box: the wheelbase fits in the length."""
    if geometry.wheelbase > geometry.length:
        raise fail(f"{where}.wheelbase", geometry.wheelbase, f"must be at most the vehicle's length ({geometry.length:g} m)")


_register_leaf_classes()
