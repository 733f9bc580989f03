"""A sweep specification (``xsf-sitl sweep SPEC.toml``): a TOML file naming the axes whose product is the set of
flights, validated into a :class:`SweepSpec` of plain data (README, "Sweeps").

    mission = "hover"                  # a shipped mission or a file (relative to this file); or a list of them
    vehicle = "xsf"                    # the base vehicle: a shipped one or a file (default xsf); or a list
    model = ["flexible", "rigid"]
    seeds = "0..7"                     # A..B (both included), one seed, or a list of seeds
    wind = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]      # N,E,D m/s (fly --wind), or a list of them
    turbulence = ["none", "light"]     # fly --turbulence
    gust = [2.0, 0.0, 0.0, 8.0, 2.0]   # N,E,D,START_S,DURATION_S (fly --gust), [] for none, or a list of them
    stop_outside_linear_range = false  # fly --stop-outside-linear-range (one value, not an axis)

    [overrides]                        # vehicle fields by path in the vehicle file, each one value or a list
    "arm.youngs_modulus_pa" = [1.15e9, 1.15e10, 1.15e11]

    [params]                           # built-in firmware parameters (firmware_bridge/params.py), the same
    MC_ROLL_P = [4.0, 6.0]

Every setting is one value or a list of values (an axis); the flights are the product of all the lists, in the
order of :data:`SETTINGS` (the seeds vary fastest).  A vehicle override is applied by a vehicle file of the
overrides whose ``base`` is the base vehicle (``vehicle.py``: the same validation as every vehicle file, and the
built-in firmware reads the same file); an unknown field path is a bad spec.  Every error is one
:class:`SpecError` line naming the spec file and the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import tempfile
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

from firmware_bridge.params import ParamError, Params

from .. import find_shipped
from ..dynamics.wind import TURBULENCE_LEVELS, Gust, WindSpec
from ..vehicle import BASE_KEY, Vehicle, VehicleError, default_vehicle_path, find_vehicle, load_vehicle
from ..wire.mission_file import find_mission, load_mission

MODELS = ("flexible", "rigid")
SETTINGS = ("mission", "vehicle", "model", "wind", "turbulence", "gust", "seeds")  # the top-level axes, in order
OPTIONS = ("stop_outside_linear_range",)  # top-level keys of one value
TABLES = ("overrides", "params")
RESERVED_PARAMS = ("NAV_DLL_ACT", "MAV_SYS_ID")  # fly sets them (its link-loss failsafe off, the system id)
FIELD_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
SEED_RANGE = re.compile(r"\s*(\d+)\s*\.\.\s*(\d+)\s*$")
SPEC_SUFFIXES = (".toml",)


class SpecError(ValueError):
    """A bad sweep spec: one line, "SPEC: KEY: what is wrong"."""


@dataclass(frozen=True)
class Flight:
    """One flight of a sweep: everything ``fly`` is given, as plain data (file paths absolute)."""

    mission: str
    vehicle: str
    model: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()  # vehicle field path, value
    params: tuple[tuple[str, float], ...] = ()  # firmware parameter, value
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str = "none"
    gust: tuple[float, ...] = ()  # N, E, D, START_S, DURATION_S, or none
    stop_outside_linear_range: bool = False

    @property
    def key(self) -> str:
        """The flight's inputs as canonical JSON: two flights with the same key fly the same (``--resume``)."""
        return json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))

    @property
    def flight_id(self) -> str:
        """A short name of the key (its recording's file name)."""
        return hashlib.sha256(self.key.encode()).hexdigest()[:12]

    def wind_spec(self) -> WindSpec | None:
        """The wind as ``fly``'s flags give it: None when there is none."""
        gusts = (Gust(self.gust[:3], self.gust[3], self.gust[4]),) if self.gust else ()
        spec = WindSpec(self.wind, gusts, self.turbulence)
        return None if spec.calm else spec

    def columns(self) -> dict[str, Any]:
        """The flight's values as the columns of its row: settings by name, overrides by field path, parameters
        by name; vectors as comma-separated text, as ``fly``'s flags take them."""
        return {
            "mission": Path(self.mission).stem,
            "vehicle": Path(self.vehicle).stem,
            "model": self.model,
            "seed": self.seed,
            **dict(self.overrides),
            **dict(self.params),
            "wind": _vector_text(self.wind),
            "turbulence": self.turbulence,
            "gust": _vector_text(self.gust) if self.gust else "none",
        }


@dataclass(frozen=True)
class SweepSpec:
    """A validated spec: each setting's values (one or more), in :data:`SETTINGS` order, then the overrides and
    parameters."""

    source: Path
    missions: tuple[str, ...]
    vehicles: tuple[str, ...]
    models: tuple[str, ...]
    winds: tuple[tuple[float, float, float], ...]
    turbulences: tuple[str, ...]
    gusts: tuple[tuple[float, ...], ...]
    seeds: tuple[int, ...]
    overrides: tuple[tuple[str, tuple[Any, ...]], ...]
    params: tuple[tuple[str, tuple[float, ...]], ...]
    stop_outside_linear_range: bool = False

    def flights(self) -> list[Flight]:
        """The product of the axes, the seeds varying fastest."""
        override_names = [name for name, _ in self.overrides]
        param_names = [name for name, _ in self.params]
        flights = []
        for mission, vehicle, model, wind, turbulence, gust, *rest in itertools.product(
                self.missions, self.vehicles, self.models, self.winds, self.turbulences, self.gusts,
                *(values for _, values in self.overrides), *(values for _, values in self.params), self.seeds):
            *values, seed = rest  # the overrides' values, then the parameters'
            flights.append(Flight(mission, vehicle, model, seed,
                                  tuple(zip(override_names, values[:len(override_names)])),
                                  tuple(zip(param_names, values[len(override_names):])),
                                  wind, turbulence, gust, self.stop_outside_linear_range))
        return flights

    def axes(self) -> dict[str, tuple[Any, ...]]:
        """Each row column of a setting, override or parameter and its values in the spec (as in the rows)."""
        return {
            "mission": tuple(Path(m).stem for m in self.missions),
            "vehicle": tuple(Path(v).stem for v in self.vehicles),
            "model": self.models,
            **dict(self.overrides),
            **dict(self.params),
            "wind": tuple(_vector_text(w) for w in self.winds),
            "turbulence": self.turbulences,
            "gust": tuple(_vector_text(g) if g else "none" for g in self.gusts),
            "seed": self.seeds,
        }


def find_spec(name_or_path: str | os.PathLike[str]) -> Path:
    """The spec a user names: a file, or the name of a shipped one (``stiffness``: ``sweeps/stiffness.toml``)."""
    return find_shipped(name_or_path, "sweeps", SPEC_SUFFIXES, SpecError)


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a spec; every value is checked here (missions and vehicles loaded, each combination of
    overrides validated as a vehicle file), so that a sweep never starts on a bad one.  Raises :class:`SpecError`."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SpecError(f"{path}: cannot read sweep spec: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not a UTF-8 text file (byte {exc.start}): not a sweep spec") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    reader = _Reader(path)
    unknown = sorted(set(data) - set(SETTINGS) - set(OPTIONS) - set(TABLES))
    if unknown:
        raise reader.error(unknown[0], f"unknown key (known: {', '.join((*SETTINGS, *OPTIONS, *TABLES))})")
    if "mission" not in data:
        raise reader.error("mission", "missing: name a shipped mission or a mission file")
    missions = tuple(reader.file(data, "mission", find_mission, _check_mission))
    vehicles = tuple(reader.file(data, "vehicle", find_vehicle, load_vehicle, str(default_vehicle_path())))
    models = tuple(reader.choices(data, "model", MODELS, "flexible"))
    winds = tuple(tuple(v) for v in reader.vectors(data, "wind", 3, (0.0, 0.0, 0.0)))
    turbulences = tuple(reader.choices(data, "turbulence", TURBULENCE_LEVELS, "none"))
    gusts = tuple(tuple(v) for v in reader.vectors(data, "gust", 5, (), allow_empty=True))
    for gust in gusts:
        if gust:
            try:
                Gust(gust[:3], gust[3], gust[4])
            except ValueError as exc:
                raise reader.error("gust", str(exc)) from None
    seeds = tuple(reader.seeds(data))
    stop = data.get("stop_outside_linear_range", False)
    if not isinstance(stop, bool):
        raise reader.error("stop_outside_linear_range", f"must be true or false, got {stop!r}")
    overrides = reader.overrides(data.get("overrides", {}))
    params = reader.params(data.get("params", {}))
    for vehicle in vehicles:  # every vehicle the sweep will fly, validated as its flights will load it
        for values in itertools.product(*(v for _, v in overrides)):
            chosen = tuple(zip((n for n, _ in overrides), values))
            try:
                with tempfile.TemporaryDirectory(prefix="xsf-sweep-") as folder:
                    vehicle_with_overrides(vehicle, chosen, folder)
            except VehicleError as exc:
                field = exc.field if exc.field in dict(chosen) else chosen[0][0] if chosen else "vehicle"
                key = f"overrides.\"{field}\"" if chosen else "vehicle"
                raise reader.error(key, f"{_vehicle_reason(exc)} (with {_overrides_text(chosen)})") from None
    return SweepSpec(path, missions, vehicles, models, winds, turbulences, gusts, seeds, overrides, params, stop)


def vehicle_with_overrides(vehicle_path: str | os.PathLike[str], overrides: tuple[tuple[str, Any], ...],
                           folder: str | os.PathLike[str]) -> Vehicle:
    """The vehicle of ``vehicle_path`` with ``overrides`` (field path, value): without any, the file itself; else a
    vehicle file ``folder/vehicle.toml`` of the overrides with the base vehicle as its ``base``, loaded (and
    validated) as every vehicle file.  The built-in firmware reads the same file (``Vehicle.source``)."""
    if not overrides:
        return load_vehicle(vehicle_path)
    lines = [f"{BASE_KEY} = {_toml_value(str(Path(vehicle_path).resolve()))}"]
    lines += [".".join(json.dumps(part) for part in name.split(".")) + f" = {_toml_value(value)}"
              for name, value in overrides]
    path = Path(folder) / "vehicle.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return load_vehicle(path)


class _Reader:
    """Reads the settings of one spec, each error a :class:`SpecError` naming the file and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, key: str, text: str) -> SpecError:
        return SpecError(f"{self.path}: {key}: {text}")

    def values(self, data: dict[str, Any], key: str, default: Any,
               single: Callable[[Any], bool] = lambda v: not isinstance(v, list)) -> list[Any]:
        """The key's value as a list of values: one value (``single(v)``) or a non-empty list without repeats."""
        raw = data.get(key, default)
        values = [raw] if single(raw) else raw
        if not values:
            raise self.error(key, "an empty list: give one value or a list of values")
        repeated = [v for i, v in enumerate(values) if v in values[:i]]
        if repeated:
            raise self.error(key, f"{repeated[0]!r} is listed twice")
        return values

    def file(self, data: dict[str, Any], key: str, find: Callable[[str], Path], load: Callable[[Path], Any],
             default: str | None = None) -> list[str]:
        """Shipped names or files (relative to the spec), each loaded; their absolute paths."""
        paths = []
        for value in self.values(data, key, default):
            if not isinstance(value, str) or not value:
                raise self.error(key, f"expected a shipped name or a file, got {value!r}")
            local = self.path.parent / value
            try:
                found = local if local.is_file() else find(value)
                load(found)
            except (ValueError, OSError) as exc:
                raise self.error(key, str(exc)) from None
            paths.append(str(Path(found).resolve()))
        return paths

    def choices(self, data: dict[str, Any], key: str, choices: tuple[str, ...], default: str) -> list[str]:
        values = self.values(data, key, default)
        for value in values:
            if value not in choices:
                raise self.error(key, f"{value!r} is not one of {', '.join(choices)}")
        return values

    def vectors(self, data: dict[str, Any], key: str, length: int, default: tuple[float, ...],
                allow_empty: bool = False) -> list[tuple[float, ...]]:
        """Vectors of ``length`` finite numbers: one vector or a list of them (``allow_empty``: [] is none)."""
        def single(v: Any) -> bool:
            return isinstance(v, (list, tuple)) and all(not isinstance(x, list) for x in v) and (
                len(v) > 0 or allow_empty)

        values = self.values(data, key, default, single)
        vectors = []
        for value in values:
            numbers = value if isinstance(value, (list, tuple)) else [value]
            if not ((allow_empty and len(numbers) == 0) or len(numbers) == length) or not all(
                    _is_number(x) and math.isfinite(x) for x in numbers):
                what = f"{length} finite numbers" + (" or []" if allow_empty else "")
                raise self.error(key, f"expected {what} or a list of them, got {value!r}")
            vectors.append(tuple(float(x) for x in numbers))
        return vectors

    def seeds(self, data: dict[str, Any]) -> range | list[int]:
        raw = data.get("seeds", 0)
        if isinstance(raw, str):
            found = SEED_RANGE.match(raw)
            if found is None:
                raise self.error("seeds", f"expected A..B (both included), a seed or a list of seeds, got {raw!r}")
            first, last = int(found.group(1)), int(found.group(2))
            if last < first:
                raise self.error("seeds", f"empty range {raw!r}: the last seed comes before the first")
            return range(first, last + 1)
        values = self.values(data, "seeds", 0)
        for value in values:
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise self.error("seeds", f"a seed is a whole number >= 0, got {value!r}")
        return values

    def table(self, data: Any, key: str) -> dict[str, Any]:
        if not isinstance(data, dict):
            raise self.error(key, "must be a table ([overrides] / [params])")
        return data

    def overrides(self, data: Any) -> tuple[tuple[str, tuple[Any, ...]], ...]:
        """Field paths (dotted, tables only) and their values, checked one by one on the base vehicle later."""
        data = self.table(data, "overrides")
        # TOML reads "arm.youngs_modulus_pa" (quoted) as one key and arm.youngs_modulus_pa (bare) as a table: both
        flat = _flatten(data)
        result = []
        for name, raw in flat.items():
            key = f"overrides.\"{name}\""
            if not FIELD_PATH.match(name):
                raise self.error(key, "a field path is dotted names of the vehicle file's tables, "
                                      "e.g. \"arm.youngs_modulus_pa\"")
            if name.split(".")[0] == BASE_KEY:
                raise self.error(key, "the base vehicle is the spec's vehicle key")
            values = self.values(flat, name, None)
            for value in values:
                if isinstance(value, (dict, list)) or (_is_number(value) and not math.isfinite(value)):
                    raise self.error(key, f"expected a number, text or true/false, got {value!r}")
            result.append((name, tuple(values)))
        return tuple(result)

    def params(self, data: Any) -> tuple[tuple[str, tuple[float, ...]], ...]:
        data = self.table(data, "params")
        result = []
        for name in data:
            key = f"params.{name}"
            if name in RESERVED_PARAMS:
                raise self.error(key, f"fly sets it ({', '.join(RESERVED_PARAMS)})")
            values = self.values(data, name, None)
            for value in values:
                if not _is_number(value):
                    raise self.error(key, f"expected a number, got {value!r}")
                try:
                    Params({name: value})
                except ParamError as exc:
                    raise self.error(key, str(exc)) from None
            result.append((name, tuple(values)))
        return tuple(result)


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            flat.update(_flatten(value, name))
        else:
            flat[name] = value
    return flat


def _check_mission(path: Path) -> None:
    load_mission(path)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _vector_text(values: tuple[float, ...]) -> str:
    return ",".join(f"{v:g}" for v in values)


def _toml_value(value: Any) -> str:
    """A TOML literal of a number, text or boolean (JSON's string escapes are TOML's)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return json.dumps(value)


def _vehicle_reason(exc: Exception) -> str:
    """A VehicleError's text without the file it names first and the base chain (a file of the sweep's own)."""
    text = re.sub(r" \(base chain: .*\)$", "", str(exc))
    return text.split(": ", 1)[1] if ": " in text else text


def _overrides_text(overrides: tuple[tuple[str, Any], ...]) -> str:
    return ", ".join(f"{name} = {value!r}" for name, value in overrides)
