"""Scenario: every model parameter as validated dataclasses, in SI units.

Two TOML formats are read (``plant/scenarios/default.toml`` when no file is given):

* the paper's format (Table 1): ``[shaft]``, ``[disk]``, ``[journal]``, ``[bearing]``, ``[foundation]``,
  ``[control]``, ``[mesh]``, ``[environment]``: one uniform shaft, one disk, journals at both ends;
* the general format, recognised by ``[[sections]]``: shaft sections, any number of disks, bearings
  anywhere on their own foundations (or rigid ground) and actuators (see :mod:`plant.layout`).

Either is overridden with ``key=value`` strings such as ``bearing.length=0.0175`` (paper format) or
``bearings.2.viscosity=0.03`` (general format, 1-based list items); ``control.gamma=...`` sets the
gain of every actuator in both. ``Scenario.layout`` is the resolved geometry the model assembles.

Layer 3 (model): may import layers 0-3 (jets, reduction core, actuator, model).
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from plant.layout import RotorLayout, layout_from_dict, legacy_layout
from plant.scenario_check import ScenarioError, check_number

__all__ = ["Scenario", "ScenarioError", "apply_overrides", "load_scenario", "resolve_scenario", "scenario_from_dict"]


def _check(key: str, value: float, lo: float, hi: float, *, open_lo: bool = False) -> None:
    check_number(key, value, lo, hi, open_lo=open_lo)


@dataclass(frozen=True)
class Shaft:
    length: float = 0.600
    diameter: float = 0.012
    youngs_modulus: float = 210e9
    poisson_ratio: float = 0.3
    density: float = 7800.0
    damping_alpha: float = 0.0
    damping_beta: float = 0.0

    def validate(self) -> None:
        _check("shaft.length", self.length, 0.0, 100.0, open_lo=True)
        _check("shaft.diameter", self.diameter, 0.0, 10.0, open_lo=True)
        _check("shaft.youngs_modulus", self.youngs_modulus, 1e6, 1e16)
        _check("shaft.poisson_ratio", self.poisson_ratio, 0.0, 0.5)
        _check("shaft.density", self.density, 1.0, 1e5)
        _check("shaft.damping_alpha", self.damping_alpha, 0.0, 1e4)
        _check("shaft.damping_beta", self.damping_beta, 0.0, 1e-2)


@dataclass(frozen=True)
class Disk:
    diameter: float = 0.120
    thickness: float = 0.020
    position: float = 0.5

    def validate(self) -> None:
        _check("disk.diameter", self.diameter, 0.0, 20.0)
        _check("disk.thickness", self.thickness, 0.0, 10.0)
        _check("disk.position", self.position, 0.0, 1.0)


@dataclass(frozen=True)
class Journal:
    diameter: float = 0.031
    rotor_mass: float = 2.45

    def validate(self) -> None:
        _check("journal.diameter", self.diameter, 0.0, 10.0, open_lo=True)
        _check("journal.rotor_mass", self.rotor_mass, 0.0, 1e6, open_lo=True)


@dataclass(frozen=True)
class Bearing:
    length: float = 0.020
    viscosity: float = 0.028
    radial_clearance: float = 90e-6

    def validate(self) -> None:
        _check("bearing.length", self.length, 0.0, 10.0, open_lo=True)
        _check("bearing.viscosity", self.viscosity, 0.0, 10.0, open_lo=True)
        _check("bearing.radial_clearance", self.radial_clearance, 1e-7, 1e-2)


@dataclass(frozen=True)
class Foundation:
    mass_ratio: float = 0.1
    stiffness: float = 1e5
    damping_ratio: float = 0.1

    def validate(self) -> None:
        _check("foundation.mass_ratio", self.mass_ratio, 1e-4, 1e4)
        _check("foundation.stiffness", self.stiffness, 1.0, 1e14)
        _check("foundation.damping_ratio", self.damping_ratio, 0.0, 1e3)


@dataclass(frozen=True)
class Control:
    gamma: float = 0.0

    def validate(self) -> None:
        _check("control.gamma", self.gamma, -1e20, 1e20)


@dataclass(frozen=True)
class Mesh:
    elements: int = 8

    def validate(self) -> None:
        if not isinstance(self.elements, int) or isinstance(self.elements, bool):
            raise ScenarioError(f"mesh.elements = {self.elements!r} must be an integer")
        if self.elements < 2 or self.elements > 4096:
            raise ScenarioError(
                f"mesh.elements = {self.elements!r} is outside its allowed range [2, 4096]"
            )


@dataclass(frozen=True)
class Environment:
    gravity: float = 9.81

    def validate(self) -> None:
        _check("environment.gravity", self.gravity, 0.0, 1e3)


@dataclass(frozen=True)
class Scenario:
    """All parameters of the rotor-foundation-bearing system, SI units.

    The paper's format fills the named sections (paper Table 1); the general format is kept as its
    TOML data in ``rotor_data`` (the paper's sections then keep their defaults and are not used).
    """

    name: str = "paper-table1"
    shaft: Shaft = field(default_factory=Shaft)
    disk: Disk = field(default_factory=Disk)
    journal: Journal = field(default_factory=Journal)
    bearing: Bearing = field(default_factory=Bearing)
    foundation: Foundation = field(default_factory=Foundation)
    control: Control = field(default_factory=Control)
    mesh: Mesh = field(default_factory=Mesh)
    environment: Environment = field(default_factory=Environment)
    rotor_data: dict[str, Any] | None = field(default=None, hash=False, compare=True)

    def __post_init__(self) -> None:
        if self.rotor_data is not None:
            object.__setattr__(self, "_layout", layout_from_dict({"name": self.name, **self.rotor_data}))
            return
        for f in fields(self):
            part = getattr(self, f.name)
            if hasattr(part, "validate"):
                part.validate()
        if self.journal.diameter <= self.shaft.diameter:
            raise ScenarioError(
                f"journal.diameter = {self.journal.diameter!r} must exceed "
                f"shaft.diameter = {self.shaft.diameter!r} (the journal is a sleeve on the shaft)"
            )

    @property
    def is_general(self) -> bool:
        """True for the general format (sections, disks, bearings, actuators)."""
        return self.rotor_data is not None

    @property
    def layout(self) -> RotorLayout:
        """The resolved geometry (the paper's format becomes its one-disk, two-bearing instance)."""
        return self._layout if self.rotor_data is not None else legacy_layout(self)

    def replace(self, **overrides: Any) -> Scenario:
        """Return a copy with dotted-key overrides, e.g. ``replace(**{"bearing.length": 0.0175})``."""
        return apply_overrides(self, [f"{k}={v!r}" for k, v in overrides.items()])

    def to_dict(self) -> dict[str, Any]:
        """The scenario as its TOML layout (nested dicts)."""
        if self.rotor_data is not None:
            return {"name": self.name, **copy.deepcopy(self.rotor_data)}
        d = dataclasses.asdict(self)
        del d["rotor_data"]
        return d

_PART_CLASSES: dict[str, type] = {
    "shaft": Shaft, "disk": Disk, "journal": Journal, "bearing": Bearing,
    "foundation": Foundation, "control": Control, "mesh": Mesh, "environment": Environment,
}


def _coerce(key: str, cls: type, name: str, value: Any) -> Any:
    default = getattr(cls(), name)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ScenarioError(f"{key} = {value!r} must be true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise ScenarioError(f"{key} = {value!r} must be an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{key} = {value!r} must be a number (SI units)")
        return float(value)
    return value


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Build a validated Scenario from a nested dict (the TOML layout of either format)."""
    if "sections" in data:
        name = data.get("name", "scenario")
        if not isinstance(name, str):
            raise ScenarioError(f"name = {name!r} must be a string")
        return Scenario(name=name, rotor_data={k: copy.deepcopy(v) for k, v in data.items() if k != "name"})
    unknown = set(data) - set(_PART_CLASSES) - {"name"}
    if unknown:
        raise ScenarioError(
            f"unknown scenario section(s) {sorted(unknown)}; allowed: {sorted(_PART_CLASSES)}"
        )
    parts: dict[str, Any] = {}
    for section, cls in _PART_CLASSES.items():
        values = data.get(section, {})
        if not isinstance(values, dict):
            raise ScenarioError(f"[{section}] must be a table")
        allowed = {f.name for f in fields(cls)}
        bad = set(values) - allowed
        if bad:
            raise ScenarioError(
                f"unknown key(s) {sorted(f'{section}.{b}' for b in bad)}; "
                f"allowed in [{section}]: {sorted(allowed)}"
            )
        kwargs = {k: _coerce(f"{section}.{k}", cls, k, v) for k, v in values.items()}
        parts[section] = cls(**kwargs)
    name = data.get("name", "scenario")
    if not isinstance(name, str):
        raise ScenarioError(f"name = {name!r} must be a string")
    return Scenario(name=name, **parts)


def default_scenario_path() -> Path:
    return Path(str(resources.files("plant") / "scenarios" / "default.toml"))


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load a scenario TOML file (the packaged default when ``path`` is None)."""
    p = Path(path) if path is not None else default_scenario_path()
    try:
        with open(p, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(f"scenario file {str(p)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario file {str(p)!r} is not valid TOML: {exc}") from None
    return scenario_from_dict(data)


def _parse_value(key: str, text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        try:
            return float(text)
        except ValueError:
            raise ScenarioError(f"--set {key}={text}: {text!r} is not a number") from None


def _set_general(data: dict[str, Any], key: str, value: Any) -> None:
    """Set a dotted path in the general format's data; list items are numbered from 1."""
    if key == "control.gamma":  # every actuator's gain, as in the paper's format
        for act in data.get("actuators", []):
            act["gamma"] = value
        return
    parts = key.split(".")
    node: Any = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            if not part.isdigit() or not 1 <= int(part) <= len(node):
                raise ScenarioError(f"--set {key}: {where!r} needs an item number in [1, {len(node)}]")
            if last:
                raise ScenarioError(f"--set {key}: cannot replace a whole table")
            node = node[int(part) - 1]
        elif isinstance(node, dict):
            if last:
                if isinstance(node.get(part), dict | list):
                    raise ScenarioError(f"--set {key}: cannot replace a whole table")
                node[part] = value  # unknown keys are refused by the validation that follows
            else:
                if part not in node:
                    raise ScenarioError(f"--set {key}: {where!r} does not exist in the scenario")
                node = node[part]
        else:
            raise ScenarioError(f"--set {key}: {'.'.join(parts[:i])!r} is a value, not a table")


def apply_overrides(scenario: Scenario, assignments: list[str]) -> Scenario:
    """Apply ``section.key=value`` overrides (values in SI units) and re-validate."""
    data = scenario.to_dict()
    for item in assignments:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected section.key=value, e.g. bearing.length=0.0175")
        key, text = (s.strip() for s in item.split("=", 1))
        if key == "name":
            data["name"] = text
            continue
        if scenario.is_general:
            _set_general(data, key, _parse_value(key, text))
            continue
        section, _, name = key.partition(".")
        if section not in _PART_CLASSES or not name:
            raise ScenarioError(f"--set {key}: unknown key; sections are {sorted(_PART_CLASSES)}")
        allowed = {f.name for f in fields(_PART_CLASSES[section])}
        if name not in allowed:
            raise ScenarioError(f"--set {key}: unknown key; allowed in [{section}]: {sorted(allowed)}")
        data[section][name] = _parse_value(key, text)
    return scenario_from_dict(data)


def resolve_scenario(path: str | Path | None = None, assignments: list[str] | None = None) -> Scenario:
    """The scenario every command uses: file (or default), then ``--set`` overrides."""
    sc = load_scenario(path)
    return apply_overrides(sc, assignments or []) if assignments else sc
