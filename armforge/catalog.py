"""Module catalogs: plain data loaded from TOML, validated on load.

A catalog lists modules in four groups. The order of modules in the file is the order of actions in
every environment and network, so a catalog's `sha256` identifies what a trained policy expects.

Connection rules are data too: a catalog declares its `interfaces` once, the interface the base offers
(`base_output`), and for each module the interfaces its input accepts (`inputs`) and the one its output
offers (`output`; an end-effector has none: it ends the arm). `arrangement.allowed_next` reads only these.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from armforge.errors import CatalogError

Group = Literal["actuator", "bracket", "link", "end_effector"]
GROUPS: tuple[Group, ...] = ("actuator", "bracket", "link", "end_effector")

LINK_EXTENSION_RANGE_M = (0.0, 0.75)
LINK_TWIST_RANGE_RAD = (0.0, 2.0 * math.pi)
LINK_OFFSET_M = 0.02
"""Half the height of the X5 link's end brackets: the output frame sits 0.02 * (1 + cos(twist)) above."""
LINK_MASS_KG = 0.199
LINK_MASS_PER_M_KG = 0.4
"""The X5 link's mass is LINK_MASS_KG + LINK_MASS_PER_M_KG * extension: hebi-py's robot model (2.16),
the judge of what can be built, rather than hebi_description's 0.4 * (extension + 0.03) + 0.26 kg."""

HRDF_TYPES: Mapping[Group, tuple[str, ...]] = {
    "actuator": ("X5-1", "X5-4", "X5-9", "X8-3", "X8-9", "X8-16"),
    "bracket": ("X5LightLeft", "X5LightRight", "X5HeavyLeftInside", "X5HeavyLeftOutside",
                "X5HeavyRightInside", "X5HeavyRightOutside"),
    "link": ("X5",),
    "end_effector": ("Custom",),
}
"""The HEBI parts a module's `hrdf_type` may name, per group, spelt as HEBI's HRDF format spells them.
A `Custom` end-effector is described in the HRDF by the catalog's own mass, centre of mass and output."""

NO_PATH = 1 << 30
"""`Catalog.finish_steps` of a module from which no end-effector can be reached (refused on load)."""


def link_mass_kg(extension_m: float) -> float:
    """Mass of an X5 link of the given extension, in kg (hebi-py's formula: 0.4 * extension + 0.199)."""
    return LINK_MASS_KG + LINK_MASS_PER_M_KG * extension_m


@dataclass(frozen=True)
class Module:
    """One catalog entry. Lengths in m, masses in kg, angles in rad, torques in N*m.

    Fields a group does not use keep their defaults. A link with `variables` is continuous: its
    extension and twist are design variables chosen per arrangement, inside the given ranges.
    Frames: every offset and centre of mass is given in the module's input frame.
    """

    name: str
    group: Group
    inputs: tuple[str, ...] = ()
    """Interfaces this module's input accepts (the base's, or a previous module's output)."""
    output: str | None = None
    """The interface this module's output offers; None for an end-effector, which ends the arm."""
    hrdf_type: str | None = None
    """HEBI's name of this part in HRDF (see HRDF_TYPES); None: not a HEBI part (no HRDF export)."""
    mass_kg: float = 0.0
    com_xyz_m: tuple[float, float, float] | None = None
    """Centre of mass in the input frame; None: half way to the output (links: always computed)."""
    peak_torque_nm: float = 0.0
    """Actuators: the peak (intermittent) torque rating."""
    continuous_torque_nm: float = 0.0
    """Actuators: the continuous torque rating."""
    torque_source: str = ""
    """Actuators: where the two torque ratings come from."""
    output_offset_m: float = 0.0
    radius_m: float = 0.037
    output_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    output_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    extension_m: float = 0.0
    twist_rad: float = 0.0
    extension_range_m: tuple[float, float] | None = None
    twist_range_rad: tuple[float, float] | None = None

    @property
    def is_actuator(self) -> bool:
        return self.group == "actuator"

    @property
    def is_end_effector(self) -> bool:
        return self.group == "end_effector"

    @property
    def variables(self) -> tuple[str, ...]:
        """Names of this module's continuous design variables (empty for discrete modules)."""
        return ("extension_m", "twist_rad") if self.extension_range_m is not None else ()

    @property
    def variable_bounds(self) -> tuple[tuple[float, float], ...]:
        """(low, high) per design variable, in the order of `variables`."""
        if self.extension_range_m is None or self.twist_range_rad is None:
            return ()
        return (self.extension_range_m, self.twist_range_rad)

    def link_extension_twist(self, values: Sequence[float] = ()) -> tuple[float, float]:
        """(extension m, twist rad) of a link with the given design variables (presets: their own)."""
        return (values[0], values[1]) if self.variables else (self.extension_m, self.twist_rad)

    def mass_for(self, values: Sequence[float] = ()) -> float:
        """Mass in kg of this module with the given design variables (links depend on extension)."""
        if self.group == "link":
            return link_mass_kg(self.link_extension_twist(values)[0])
        return self.mass_kg

    def com_for(self, values: Sequence[float] = ()) -> tuple[float, float, float]:
        """Centre of mass (x, y, z) in m in this module's input frame, with the given design variables.

        An actuator's mass is its housing, fixed to the input: it does not turn with the joint.
        """
        if self.group == "link":
            return (self.link_extension_twist(values)[0] / 2.0, 0.0, LINK_OFFSET_M)
        if self.com_xyz_m is not None:
            return self.com_xyz_m
        if self.group == "actuator":
            return (0.0, 0.0, self.output_offset_m / 2.0)
        x, y, z = self.output_xyz_m
        return (x / 2.0, y / 2.0, z / 2.0)


@dataclass(frozen=True)
class Catalog:
    """An ordered, immutable set of modules and its connection interfaces. `sha256` hashes the source text."""

    name: str
    description: str
    modules: tuple[Module, ...]
    max_modules: int
    sha256: str
    interfaces: tuple[str, ...]
    base_output: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_name", {m.name: i for i, m in enumerate(self.modules)})
        links = [i for i, m in enumerate(self.modules) if m.group == "link" and m.variables]
        object.__setattr__(self, "_continuous_link", links[0] if links else None)
        accepts = {face: np.array([face in m.inputs for m in self.modules], dtype=bool) for face in self.interfaces}
        object.__setattr__(self, "_accepts", accepts)
        object.__setattr__(self, "_finish", np.array(_finish_steps(self.modules), dtype=np.int64))

    def __len__(self) -> int:
        return len(self.modules)

    def index(self, name: str) -> int:
        """Position of the named module; raises CatalogError naming the known modules otherwise."""
        by_name: dict[str, int] = self._by_name  # type: ignore[attr-defined]
        try:
            return by_name[name]
        except KeyError:
            known = ", ".join(m.name for m in self.modules)
            raise CatalogError(f"unknown module {name!r} in catalog {self.name!r} (known: {known})") from None

    def module(self, name: str) -> Module:
        return self.modules[self.index(name)]

    def names(self) -> list[str]:
        return [m.name for m in self.modules]

    @property
    def continuous_link(self) -> int | None:
        """Index of the catalog's continuous link (the first link with design variables), or None."""
        index: int | None = self._continuous_link  # type: ignore[attr-defined]
        return index

    def in_group(self, group: Group) -> list[int]:
        """Indices of the modules in one group, in catalog order."""
        return [i for i, m in enumerate(self.modules) if m.group == group]

    def accepting(self, interface: str) -> np.ndarray:
        """A fresh boolean mask over modules: which accept `interface` at their input."""
        accepts: dict[str, np.ndarray] = self._accepts  # type: ignore[attr-defined]
        return accepts[interface].copy()

    def accepts(self, interface: str, index: int) -> bool:
        """Whether module `index` accepts `interface` at its input (`accepting`'s entry, without a copy)."""
        accepts: dict[str, np.ndarray] = self._accepts  # type: ignore[attr-defined]
        return bool(accepts[interface][index])

    @property
    def finish_steps(self) -> np.ndarray:
        """(n_modules,) int: the fewest modules that must follow each module to end with an end-effector."""
        finish: np.ndarray = self._finish  # type: ignore[attr-defined]
        return finish


def _finish_steps(modules: Sequence[Module]) -> list[int]:
    """Per module, the fewest further modules to an end-effector (0 for one; NO_PATH when none can follow)."""
    steps = [0 if m.is_end_effector else NO_PATH for m in modules]
    changed = True
    while changed:
        changed = False
        for i, m in enumerate(modules):
            if m.output is None:
                continue
            best = min((steps[j] + 1 for j, n in enumerate(modules) if m.output in n.inputs), default=NO_PATH)
            if best < steps[i]:
                steps[i], changed = best, True
    return steps


def _depths(modules: Sequence[Module], base_output: str) -> list[int]:
    """Per module, the earliest slot (0-based) it can take in an arm from the base (NO_PATH: never)."""
    depth = [0 if base_output in m.inputs else NO_PATH for m in modules]
    changed = True
    while changed:
        changed = False
        for i, m in enumerate(modules):
            best = min((depth[j] + 1 for j, n in enumerate(modules)
                        if n.output is not None and n.output in m.inputs and depth[j] < NO_PATH), default=NO_PATH)
            if best < depth[i]:
                depth[i], changed = best, True
    return depth


_REQUIRED: dict[Group, tuple[str, ...]] = {
    "actuator": ("inputs", "output", "mass_kg", "output_offset_m", "peak_torque_nm", "continuous_torque_nm"),
    "bracket": ("inputs", "output", "mass_kg", "output_xyz_m", "output_rpy_rad"),
    "link": ("inputs", "output"),
    "end_effector": ("inputs", "mass_kg", "output_xyz_m"),
}
_ONLY: dict[str, tuple[Group, ...]] = {
    "peak_torque_nm": ("actuator",), "continuous_torque_nm": ("actuator",), "torque_source": ("actuator",),
    "output_offset_m": ("actuator",), "mass_kg": ("actuator", "bracket", "end_effector"),
    "com_xyz_m": ("actuator", "bracket", "end_effector"),
}
"""Fields only some groups may set (a link's mass and centre of mass follow from its extension)."""
_ALLOWED = {f for f in Module.__dataclass_fields__}
_TOP_LEVEL = {"name", "description", "max_modules", "interfaces", "base_output", "module"}
_STRINGS = {"output", "hrdf_type", "torque_source"}
MAX_TORQUE_NM = 1000.0


def builtin_catalogs() -> list[str]:
    """Names of the catalogs shipped in the package."""
    files = resources.files("armforge") / "catalogs"
    return sorted(p.name.removesuffix(".toml") for p in files.iterdir() if p.name.endswith(".toml"))


def load_catalog(name_or_path: str | Path = "hebi-x") -> Catalog:
    """The named built-in catalog, or the catalog in a TOML file at that path."""
    text, where = _read_catalog_text(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CatalogError(f"{where}: not valid TOML ({exc})") from None
    return parse_catalog(data, where=where, sha256=hashlib.sha256(text.encode()).hexdigest())


def _read_catalog_text(name_or_path: str | Path) -> tuple[str, str]:
    key = str(name_or_path)
    if key in builtin_catalogs():
        resource = resources.files("armforge") / "catalogs" / f"{key}.toml"
        return resource.read_text(encoding="utf-8"), f"catalog {key!r}"
    path = Path(key)
    if path.suffix == ".toml" or path.exists():
        try:
            return path.read_text(encoding="utf-8"), str(path)
        except OSError as exc:
            raise CatalogError(f"cannot read catalog file {key}: {exc.strerror}") from None
    raise CatalogError(f"unknown catalog {key!r} (built in: {', '.join(builtin_catalogs())}; or give a .toml path)")


def parse_catalog(data: dict[str, Any], *, where: str = "catalog", sha256: str = "") -> Catalog:
    """A validated Catalog from parsed TOML data; raises CatalogError naming the first problem."""
    unknown = sorted(set(data) - _TOP_LEVEL)
    if unknown:
        raise CatalogError(f"{where}: unknown field(s) {', '.join(unknown)}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise CatalogError(f"{where}: 'name' must be a non-empty string")
    max_modules = data.get("max_modules", 10)
    if not isinstance(max_modules, int) or isinstance(max_modules, bool) or not 2 <= max_modules <= 20:
        raise CatalogError(f"{where}: 'max_modules' must be an integer in [2, 20]")
    interfaces = _names(data.get("interfaces"), f"{where}: 'interfaces'")
    if not interfaces:
        raise CatalogError(f"{where}: 'interfaces' must list the connection interfaces (e.g. [\"base\", "
                           "\"flange\", \"mount\"])")
    if len(set(interfaces)) != len(interfaces):
        raise CatalogError(f"{where}: 'interfaces' names an interface twice")
    base_output = data.get("base_output")
    if base_output not in interfaces:
        raise CatalogError(f"{where}: 'base_output' (the interface the base offers) must be one of "
                           f"'interfaces' ({', '.join(interfaces)})")
    entries = data.get("module")
    if not isinstance(entries, list) or not entries:
        raise CatalogError(f"{where}: needs at least one [[module]] table")
    modules = tuple(_parse_module(e, f"{where}, module {i + 1}", interfaces) for i, e in enumerate(entries))
    seen: set[str] = set()
    for m in modules:
        if m.name in seen:
            raise CatalogError(f"{where}: module name {m.name!r} appears twice")
        seen.add(m.name)
    for group in ("actuator", "end_effector"):
        if not any(m.group == group for m in modules):
            raise CatalogError(f"{where}: needs at least one {group} module")
    _check_connections(modules, str(base_output), max_modules, where)
    description = data.get("description", "")
    return Catalog(name, str(description), modules, max_modules, sha256, tuple(interfaces), str(base_output))


def _check_connections(modules: Sequence[Module], base_output: str, max_modules: int, where: str) -> None:
    """Every module must fit in some finished arm of at most max_modules modules."""
    finish, depth = _finish_steps(modules), _depths(modules, base_output)
    for m, steps, first in zip(modules, finish, depth, strict=True):
        if steps >= NO_PATH:
            raise CatalogError(f"{where}: module {m.name!r}: no end-effector can follow its output {m.output!r}")
        if first >= NO_PATH:
            raise CatalogError(f"{where}: module {m.name!r}: neither the base ({base_output!r}) nor any module's "
                               f"output offers its inputs ({', '.join(m.inputs)})")
        if first + 1 + steps > max_modules:
            raise CatalogError(f"{where}: module {m.name!r}: the shortest finished arm using it has "
                               f"{first + 1 + steps} modules, more than max_modules = {max_modules}")


def _parse_module(entry: Any, where: str, interfaces: Sequence[str]) -> Module:
    if not isinstance(entry, dict):
        raise CatalogError(f"{where}: must be a table")
    name = entry.get("name")
    if not isinstance(name, str) or not _is_name(name):
        raise CatalogError(f"{where}: 'name' must be a non-empty string of letters, digits, '-', '_' or '.'")
    where = f"{where} ({name})"
    unknown = sorted(set(entry) - _ALLOWED)
    if unknown:
        raise CatalogError(f"{where}: unknown field(s) {', '.join(unknown)}")
    group = entry.get("group")
    if group not in GROUPS:
        raise CatalogError(f"{where}: 'group' must be one of {', '.join(GROUPS)}")
    group = cast(Group, group)
    for field in _REQUIRED[group]:
        if field not in entry:
            raise CatalogError(f"{where}: missing {field!r}")
    for field, groups in _ONLY.items():
        if field in entry and group not in groups:
            raise CatalogError(f"{where}: {field!r} does not apply to group {group!r}"
                               + (" (a link's follows from its extension)" if group == "link" else ""))
    if group == "end_effector" and "output" in entry:
        raise CatalogError(f"{where}: an end-effector ends the arm: it takes no 'output'")
    values: dict[str, Any] = {"name": name, "group": group}
    for key, raw in entry.items():
        if key in ("name", "group"):
            continue
        if key == "inputs":
            values[key] = tuple(_names(raw, f"{where}: 'inputs'"))
            if not values[key]:
                raise CatalogError(f"{where}: 'inputs' must name at least one interface")
        elif key in _STRINGS:
            if not isinstance(raw, str) or not raw:
                raise CatalogError(f"{where}: {key!r} must be a non-empty string")
            values[key] = raw
        elif key.endswith(("_xyz_m", "_rpy_rad")):
            values[key] = _vector(raw, 3, f"{where}: {key!r}")
        elif key.endswith("_range_m") or key.endswith("_range_rad"):
            low, high = _vector(raw, 2, f"{where}: {key!r}")
            if low > high:
                raise CatalogError(f"{where}: {key!r} has low > high")
            values[key] = (low, high)
        else:
            values[key] = _number(raw, f"{where}: {key!r}")
    for face in (*values.get("inputs", ()), values.get("output")):
        if face is not None and face not in interfaces:
            raise CatalogError(f"{where}: unknown interface {face!r} (the catalog's 'interfaces': "
                               f"{', '.join(interfaces)})")
    for key in ("mass_kg", "output_offset_m", "radius_m"):
        if values.get(key, 0.0) < 0 or (key == "mass_kg" and values.get(key, 0.0) > 50):
            raise CatalogError(f"{where}: {key!r} out of range")
    if group == "actuator":
        _check_torques(values, where)
    hrdf_type = values.get("hrdf_type")
    if hrdf_type is not None and hrdf_type not in HRDF_TYPES[group]:
        raise CatalogError(f"{where}: 'hrdf_type' {hrdf_type!r} is not a HEBI {group} "
                           f"(known: {', '.join(HRDF_TYPES[group])})")
    if group == "link":
        _check_link(values, where)
    return Module(**values)


def _check_torques(values: dict[str, Any], where: str) -> None:
    peak, continuous = values["peak_torque_nm"], values["continuous_torque_nm"]
    for key, value in (("continuous_torque_nm", continuous), ("peak_torque_nm", peak)):
        if not 0 < value <= MAX_TORQUE_NM:
            raise CatalogError(f"{where}: {key!r} must be in (0, {MAX_TORQUE_NM:g}] N*m")
    if continuous > peak:
        raise CatalogError(f"{where}: 'continuous_torque_nm' ({continuous:g}) exceeds 'peak_torque_nm' ({peak:g})")


def _check_link(values: dict[str, Any], where: str) -> None:
    continuous = "extension_range_m" in values or "twist_range_rad" in values
    if continuous:
        ext = values.setdefault("extension_range_m", LINK_EXTENSION_RANGE_M)
        twist = values.setdefault("twist_range_rad", LINK_TWIST_RANGE_RAD)
        if ext[0] < 0 or ext[1] > LINK_EXTENSION_RANGE_M[1]:
            raise CatalogError(f"{where}: 'extension_range_m' must lie in [0, 0.75]")
        if twist[0] < 0 or twist[1] > LINK_TWIST_RANGE_RAD[1] + 1e-9:
            raise CatalogError(f"{where}: 'twist_range_rad' must lie in [0, 2*pi]")
    else:
        if not LINK_EXTENSION_RANGE_M[0] <= values.get("extension_m", 0.0) <= LINK_EXTENSION_RANGE_M[1]:
            raise CatalogError(f"{where}: 'extension_m' must lie in [0, 0.75]")
        if not 0.0 <= values.get("twist_rad", 0.0) < LINK_TWIST_RANGE_RAD[1]:
            raise CatalogError(f"{where}: 'twist_rad' must lie in [0, 2*pi)")
    values["mass_kg"] = link_mass_kg(values.get("extension_m", 0.0))


def _is_name(text: str) -> bool:
    return bool(text) and all(c.isalnum() or c in "-_." for c in text)


def _names(raw: Any, where: str) -> list[str]:
    if not isinstance(raw, list) or not all(isinstance(v, str) and _is_name(v) for v in raw):
        raise CatalogError(f"{where} must be a list of names (letters, digits, '-', '_' or '.')")
    return list(raw)


def _number(raw: Any, where: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(raw):
        raise CatalogError(f"{where} must be a finite number")
    return float(raw)


def _vector(raw: Any, size: int, where: str) -> Any:
    if not isinstance(raw, list) or len(raw) != size:
        raise CatalogError(f"{where} must be a list of {size} numbers")
    return tuple(_number(v, where) for v in raw)
