"""Populations of drivers: named distributions over the simulated driver (drivers.md).

A population lives in ``models/populations/<name>.toml``::

    seed = 0                          # the population's base seed
    modes = ["assistive", "neutral", "active_safety"]   # drawn uniformly
    w_HR = { uniform = [0.0, 1.0] }   # the driver's path weight
    w_AR0 = "opposite"                # 1 - w_HR (the standard cases' disagreement), or a
                                      # distribution
    [keys]                            # configuration keys drawn for every family
    "perception.human.delay" = [0.0, 0.1, 0.2, 0.3]          # a list: one of its items
    "perception.human.x_shift" = { uniform = [-15.0, 15.0] } # m
    [family.game]                     # one table per family of driver.model
    weight = 1.0                      # its share of the population
    "driver.k" = { log_uniform = [1.5, 4.5] }

A distribution is ``{ uniform = [lo, hi] }``, ``{ log_uniform = [lo, hi] }``
(0 < lo) or a list of values. Every key must be a configuration key; a drawn
driver is the configuration overrides it makes (:class:`DriverDraw`), checked
by the configuration's own rules when a run is built from it.

Draws are seeded and split: driver i of split ``train``, ``validation`` or
``test`` is drawn from its own stream, ``SeedSequence(seed, spawn_key=(split, i))``,
so that the same seed and split give the same drivers whatever N, and the
splits' streams are disjoint. Every refusal is one line naming the file and
the entry.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from ..config import SCHEMA, Config, ConfigError, models_dir

__all__ = ["Choice", "DriverDraw", "LogUniform", "Population", "Split", "Uniform"]

#: The families a population may draw (drivers.md; replay needs a recording).
FAMILIES = ("game", "two_point")
#: The modes a population may draw.
MODES = ("assistive", "neutral", "active_safety")


class Split(StrEnum):
    """The disjoint parts of a population (its value is the name and the stream index)."""

    TRAIN = "train"
    VALIDATION = "validation"
    TEST = "test"

    @property
    def stream(self) -> int:
        """The split's seed-stream index."""
        return list(Split).index(self)


@dataclass(frozen=True)
class Uniform:
    """A value drawn uniformly from [lo, hi]."""

    lo: float
    hi: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.lo, self.hi))


@dataclass(frozen=True)
class LogUniform:
    """A value whose logarithm is drawn uniformly from [log lo, log hi] (0 < lo)."""

    lo: float
    hi: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(math.exp(rng.uniform(math.log(self.lo), math.log(self.hi))))


@dataclass(frozen=True)
class Choice:
    """One of a list of values, each equally likely."""

    values: tuple[Any, ...]

    def draw(self, rng: np.random.Generator) -> Any:
        return self.values[int(rng.integers(len(self.values)))]


Distribution = Uniform | LogUniform | Choice


@dataclass(frozen=True)
class DriverDraw:
    """One drawn driver: where it comes from and the configuration it makes.

    Attributes
    ----------
    split, index
        Its split and its index in it.
    family
        ``driver.model``.
    mode
        The interaction mode of its run.
    w_HR, w_AR0
        The driver's path weight and the automation's initial weight.
    keys
        The drawn configuration values (key, value), ``driver.model`` first.
    """

    split: Split
    index: int
    family: str
    mode: str
    w_HR: float
    w_AR0: float
    keys: tuple[tuple[str, Any], ...]

    def config(self, base: Config) -> Config:
        """``base`` with the driver's keys (validated by the configuration's rules)."""
        return base.with_values(dict(self.keys))

    @property
    def label(self) -> str:
        """A short name: split, index and family."""
        return f"{self.split.value}-{self.index}-{self.family}"


def _distribution(where: str, key: str, spec: Any) -> Distribution:
    """A distribution from its TOML form, refused in one line."""
    if isinstance(spec, list):
        if not spec:
            raise ConfigError(where, key, "an empty list draws nothing")
        return Choice(tuple(spec))
    if isinstance(spec, Mapping) and len(spec) == 1:
        (kind, rng), = spec.items()
        if kind in ("uniform", "log_uniform"):
            ok = (isinstance(rng, list) and len(rng) == 2
                  and all(isinstance(v, int | float) and not isinstance(v, bool)
                          and math.isfinite(v) for v in rng) and rng[0] <= rng[1])
            if not ok:
                raise ConfigError(where, key, f"{kind} needs [lo, hi], finite, lo <= hi")
            if kind == "log_uniform":
                if rng[0] <= 0:
                    raise ConfigError(where, key, "log_uniform needs 0 < lo")
                return LogUniform(float(rng[0]), float(rng[1]))
            return Uniform(float(rng[0]), float(rng[1]))
    raise ConfigError(where, key, "must be a list of values, { uniform = [lo, hi] } or "
                      "{ log_uniform = [lo, hi] }")


def _keys(where: str, table: Mapping[str, Any]) -> tuple[tuple[str, Distribution], ...]:
    out = []
    for key, spec in table.items():
        if key not in SCHEMA:
            raise ConfigError(where, key, "is not a configuration key")
        if key == "driver.model":
            raise ConfigError(where, key, "is set by the family table, not drawn")
        out.append((key, _distribution(where, key, spec)))
    return tuple(out)


@dataclass(frozen=True)
class Population:
    """A named distribution over drivers (module docstring).

    Attributes
    ----------
    name
        Its name (the file's stem).
    seed
        Base seed of its draws.
    modes
        The modes drawn (uniformly).
    w_HR
        Distribution of the driver's path weight.
    w_AR0
        Distribution of the automation's initial weight, or None for 1 - w_HR.
    shared
        Keys drawn for every family.
    families
        (family, weight, its own keys) per family.
    """

    name: str
    seed: int
    modes: tuple[str, ...]
    w_HR: Distribution
    w_AR0: Distribution | None
    shared: tuple[tuple[str, Distribution], ...]
    families: tuple[tuple[str, float, tuple[tuple[str, Distribution], ...]], ...]

    @classmethod
    def load(cls, name: str | os.PathLike[str]) -> Population:
        """The population of a name in ``models/populations/`` or of a TOML path.

        Raises
        ------
        ConfigError
            One line naming the file and the entry at fault.
        """
        path = Path(name)
        if not path.suffix:
            path = models_dir() / "populations" / f"{name}.toml"
        where = f"population {path}"
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError("--population", str(name), f"no such population ({path})") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ConfigError("--population", str(path), f"cannot be read: {first}") from None
        return cls.from_dict(path.stem, raw, where)

    @classmethod
    def from_dict(cls, name: str, raw: Mapping[str, Any], where: str = "population"
                  ) -> Population:
        """The population of a parsed TOML table (see :meth:`load`)."""
        known = {"seed", "modes", "w_HR", "w_AR0", "keys", "family"}
        for k in raw:
            if k not in known:
                raise ConfigError(where, k, "unknown entry (seed, modes, w_HR, w_AR0, keys, "
                                  "family)")
        seed = raw.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ConfigError(where, "seed", "must be a non-negative integer")
        modes = tuple(raw.get("modes", MODES))
        if not modes or any(m not in MODES for m in modes):
            raise ConfigError(where, "modes", f"must be a non-empty list of {', '.join(MODES)}")
        w_HR = _distribution(where, "w_HR", raw.get("w_HR", {"uniform": [0.0, 1.0]}))
        a0 = raw.get("w_AR0", "opposite")
        w_AR0 = None if a0 == "opposite" else _distribution(where, "w_AR0", a0)
        for w, dist in (("w_HR", w_HR), ("w_AR0", w_AR0)):
            vals = (dist.lo, dist.hi) if isinstance(dist, Uniform | LogUniform) else (
                () if dist is None else dist.values)
            if any(not isinstance(v, int | float) or not 0.0 <= v <= 1.0 for v in vals):
                raise ConfigError(where, w, "must lie in [0, 1]")
        fam = raw.get("family", {})
        if not isinstance(fam, Mapping) or not fam:
            raise ConfigError(where, "family", "needs at least one [family.NAME] table")
        families = []
        for fname, table in fam.items():
            if fname not in FAMILIES:
                raise ConfigError(where, f"family.{fname}", "must be one of "
                                  + ", ".join(FAMILIES))
            table = dict(table)
            weight = table.pop("weight", 1.0)
            if not isinstance(weight, int | float) or not weight > 0:
                raise ConfigError(where, f"family.{fname}.weight", "must be > 0")
            families.append((fname, float(weight), _keys(f"{where} family.{fname}", table)))
        return cls(name, seed, modes, w_HR, w_AR0,
                   _keys(f"{where} keys", raw.get("keys", {})), tuple(families))

    def draw(self, split: Split | str, n: int) -> tuple[DriverDraw, ...]:
        """The first ``n`` drivers of ``split`` (module docstring)."""
        split = Split(split)
        return tuple(self.driver(split, i) for i in range(n))

    def driver(self, split: Split | str, index: int) -> DriverDraw:
        """Driver ``index`` of ``split``, from its own seed stream."""
        split = Split(split)
        rng = np.random.default_rng(np.random.SeedSequence(
            self.seed, spawn_key=(split.stream, int(index))))
        weights = np.array([w for _, w, _ in self.families])
        f = int(rng.choice(len(self.families), p=weights / weights.sum()))
        family, _, own = self.families[f]
        mode = self.modes[int(rng.integers(len(self.modes)))]
        w_HR = float(self.w_HR.draw(rng))
        w_AR0 = 1.0 - w_HR if self.w_AR0 is None else float(self.w_AR0.draw(rng))
        keys: list[tuple[str, Any]] = [("driver.model", family)]
        keys += [(k, d.draw(rng)) for k, d in (*self.shared, *own)]
        return DriverDraw(split, int(index), family, mode, w_HR, w_AR0, tuple(keys))

    @property
    def keys(self) -> Sequence[str]:
        """Every key the population draws (the data set's coordinates)."""
        seen = dict.fromkeys(k for k, _ in self.shared)
        for _, _, own in self.families:
            seen.update(dict.fromkeys(k for k, _ in own))
        return tuple(seen)
