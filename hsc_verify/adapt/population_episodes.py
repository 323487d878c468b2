"""Training episodes drawn from a population of drivers (adaptation.md, "DDPG over a
population"; drivers.md).

:class:`PopulationEpisodes` is the episode distribution of ``hsc-verify train
--population NAME``: each episode is one driver of the population's ``train``
split, its index drawn uniformly from ``0 .. size - 1`` by the environment's
generator, so every family, mode, w_HR, w_AR0 and deviation of the population
occurs in the population's own proportions (the analogue of partner diversity
in co-play training). A driver is the population's own draw
(:meth:`~hsc_verify.scenario.population.Population.driver`): the same index
gives the same driver in every training, and the splits are disjoint, so the
validation and test drivers are never trained on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..scenario.population import DriverDraw, Population, Split

__all__ = ["TRAIN_SIZE", "PopulationEpisodes"]

#: Drivers of the train split an episode is drawn from (far more than a default
#: training's episodes: almost every episode meets a new driver).
TRAIN_SIZE = 100_000


@dataclass(frozen=True)
class PopulationEpisodes:
    """Episodes over the drivers of one split of a population.

    Attributes
    ----------
    population
        The population (``models/populations/NAME.toml``).
    split
        The split the episodes draw from (``train`` for training).
    size
        Drivers of the split drawn from, uniformly by index.
    """

    population: Population
    split: Split = Split.TRAIN
    size: int = TRAIN_SIZE

    def __post_init__(self) -> None:
        if not (isinstance(self.size, int) and self.size >= 1):
            raise ValueError(f"size = {self.size}: must be an integer >= 1")

    def sample(self, rng: np.random.Generator) -> DriverDraw:
        """One episode's driver."""
        return self.population.driver(self.split, int(rng.integers(self.size)))

    def to_dict(self) -> dict[str, Any]:
        return {"population": self.population.name, "split": self.split.value,
                "size": self.size,
                "definition": f"driver index uniform in 0 .. size - 1 of the population's "
                              f"{self.split.value} split (drivers.md); its family, mode, "
                              "w_HR, w_AR0 and drawn keys as the population draws them"}
