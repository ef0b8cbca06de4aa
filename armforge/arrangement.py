"""Arrangements: ordered lists of catalog modules with their design variables, and the connection rules.

`allowed_next` is the only source of the connection rules; environments, search and the API call it.
The rules are the catalog's data: a module may follow the base or another module when its `inputs`
accept the interface offered there (`catalog.base_output`, or the previous module's `output`); an
end-effector ends the arm; at most `max_modules` modules, and only modules after which the arm can
still be finished in the slots left (so the last free slot takes only an end-effector).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armforge.catalog import Catalog, Module
from armforge.errors import ArrangementError


@dataclass(frozen=True)
class Slot:
    """One placed module: its catalog index and its design-variable values (empty when discrete)."""

    index: int
    values: tuple[float, ...] = ()


@dataclass(frozen=True)
class Arrangement:
    """An ordered arrangement of modules from one catalog. Build it with `make` or `from_names`."""

    catalog: Catalog = field(repr=False)
    slots: tuple[Slot, ...]

    @classmethod
    def make(cls, catalog: Catalog, slots: Iterable[Slot]) -> Arrangement:
        """A validated arrangement; raises ArrangementError naming the first broken rule."""
        arrangement = cls(catalog, tuple(slots))
        arrangement.validate()
        return arrangement

    @classmethod
    def from_names(cls, catalog: Catalog, items: Sequence[Any]) -> Arrangement:
        """An arrangement from module names, or (name, (extension_m, twist_rad)) pairs for continuous links."""
        slots = []
        for item in items:
            name, values = (item, ()) if isinstance(item, str) else (item[0], tuple(item[1]))
            slots.append(Slot(catalog.index(name), tuple(float(v) for v in values)))
        return cls.make(catalog, slots)

    def __len__(self) -> int:
        return len(self.slots)

    @property
    def modules(self) -> list[Module]:
        return [self.catalog.modules[s.index] for s in self.slots]

    @property
    def names(self) -> list[str]:
        return [m.name for m in self.modules]

    @property
    def is_complete(self) -> bool:
        """True when the arrangement ends with an end-effector."""
        return bool(self.slots) and self.catalog.modules[self.slots[-1].index].is_end_effector

    @property
    def n_joints(self) -> int:
        """N_J(A): the number of actuated joints."""
        return sum(1 for m in self.modules if m.is_actuator)

    @property
    def mass_kg(self) -> float:
        """M(A): the sum of module masses, in kg."""
        return float(sum(m.mass_for(s.values) for m, s in zip(self.modules, self.slots, strict=True)))

    def append(self, slot: Slot) -> Arrangement:
        """A new arrangement with one more module; raises ArrangementError if the rules forbid it."""
        mask = allowed_next(self.catalog, self)
        if not 0 <= slot.index < len(self.catalog) or not mask[slot.index]:
            name = self.catalog.modules[slot.index].name if 0 <= slot.index < len(self.catalog) else slot.index
            raise ArrangementError(f"module {name!r} may not follow {self.names or 'the base'}")
        _check_values(self.catalog.modules[slot.index], slot.values, len(self.slots))
        return Arrangement(self.catalog, (*self.slots, slot))

    def validate(self) -> None:
        """Raise ArrangementError unless every slot obeys the connection rules and variable bounds."""
        prefix = Arrangement(self.catalog, ())
        for slot in self.slots:
            prefix = prefix.append(slot)

    def one_hot(self, max_modules: int | None = None) -> np.ndarray:
        """The paper's encoding: a (max_modules, n_modules) float32 one-hot matrix, zero-padded."""
        rows = max_modules or self.catalog.max_modules
        out = np.zeros((rows, len(self.catalog)), dtype=np.float32)
        for i, slot in enumerate(self.slots[:rows]):
            out[i, slot.index] = 1.0
        return out

    def design_variables(self, max_modules: int | None = None, width: int = 2) -> np.ndarray:
        """A (max_modules, width) float32 matrix of design variables, zeros where a module has none."""
        rows = max_modules or self.catalog.max_modules
        out = np.zeros((rows, width), dtype=np.float32)
        for i, slot in enumerate(self.slots[:rows]):
            out[i, : len(slot.values)] = slot.values
        return out

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready description: catalog name and each module with group and design variables."""
        modules = []
        for m, s in zip(self.modules, self.slots, strict=True):
            item: dict[str, Any] = {"name": m.name, "group": m.group, "mass_kg": round(m.mass_for(s.values), 6)}
            item.update(dict(zip(m.variables, s.values, strict=True)))
            modules.append(item)
        return {"catalog": self.catalog.name, "modules": modules}

    @classmethod
    def from_json(cls, catalog: Catalog, data: Any) -> Arrangement:
        """Parse `{"modules": [...]}` or a bare list of modules (names or objects with variables)."""
        items = data.get("modules") if isinstance(data, dict) else data
        if isinstance(data, dict) and data.get("catalog") not in (None, catalog.name):
            raise ArrangementError(f"arrangement is for catalog {data['catalog']!r}, not {catalog.name!r}")
        if not isinstance(items, list):
            raise ArrangementError("an arrangement is a list of modules, or an object with a 'modules' list")
        slots = []
        for i, item in enumerate(items):
            slots.append(_parse_slot(catalog, item, i))
        return cls.make(catalog, slots)


def _parse_slot(catalog: Catalog, item: Any, position: int) -> Slot:
    where = f"module {position + 1}"
    if isinstance(item, str):
        item = {"name": item}
    if not isinstance(item, dict) or not isinstance(item.get("name"), str):
        raise ArrangementError(f"{where}: must be a module name or an object with a 'name'")
    module = catalog.module(item["name"])
    known = {"name", "group", "mass_kg", *module.variables}
    unknown = sorted(set(item) - known)
    if unknown:
        raise ArrangementError(f"{where} ({module.name}): unknown field(s) {', '.join(unknown)}")
    values = []
    for var in module.variables:
        if var not in item:
            raise ArrangementError(f"{where} ({module.name}): missing design variable {var!r}")
        raw = item[var]
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise ArrangementError(f"{where} ({module.name}): {var!r} must be a number")
        values.append(float(raw))
    return Slot(catalog.index(module.name), tuple(values))


def _check_values(module: Module, values: tuple[float, ...], position: int) -> None:
    where = f"module {position + 1} ({module.name})"
    if len(values) != len(module.variables):
        raise ArrangementError(f"{where}: takes {len(module.variables)} design variable(s), got {len(values)}")
    for var, value, (low, high) in zip(module.variables, values, module.variable_bounds, strict=True):
        if not math.isfinite(value) or not low <= value <= high:
            raise ArrangementError(f"{where}: {var} = {value} is outside [{low:g}, {high:g}]")


def allowed_next(catalog: Catalog, arrangement: Arrangement | Sequence[int],
                 max_modules: int | None = None) -> np.ndarray:
    """A boolean mask over catalog modules: which may be appended to this arrangement.

    Accepts an Arrangement or a sequence of catalog indices. A module is allowed when its inputs accept
    the interface the base or the last module offers, and the arm can still end with an end-effector
    within `max_modules` (default the catalog's): so the last free slot takes only an end-effector,
    and an arm built by these rules always ends finished. All False once the arm is complete or full.
    """
    indices = [s.index for s in arrangement.slots] if isinstance(arrangement, Arrangement) else list(arrangement)
    limit = max_modules or catalog.max_modules
    offered = catalog.modules[indices[-1]].output if indices else catalog.base_output
    if len(indices) >= limit or offered is None:
        return np.zeros(len(catalog), dtype=bool)
    mask = catalog.accepting(offered)
    mask &= catalog.finish_steps <= limit - len(indices) - 1
    return mask


def follows_rules(catalog: Catalog, indices: Sequence[int], max_modules: int | None = None) -> bool:
    """True when every module of the sequence of catalog indices may follow the ones before it
    (`allowed_next` at each prefix, with the same `max_modules`, one module at a time)."""
    limit = max_modules or catalog.max_modules
    finish = catalog.finish_steps
    offered: str | None = catalog.base_output
    for k, i in enumerate(indices):
        if k >= limit or offered is None or not catalog.accepts(offered, i) or finish[i] > limit - k - 1:
            return False
        offered = catalog.modules[i].output
    return True
