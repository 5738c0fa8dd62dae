"""The ``patients`` population: tissues drawn once, with a fixed seed, over documented ranges.

Each patient is a viscoelastic truth (Fung's QLV, :mod:`graspsim.tissues.qlv`) on a jaw of its
own, drawn independently per parameter:

=====================  =============================  ==========================================
parameter              distribution                   why this range
=====================  =============================  ==========================================
alpha [N]              log-uniform, 12.5 .. 50        the force scale of the exponential law:
                                                      the paper's liver value 25 N within a
                                                      factor 2 either way (the ``stiffness``
                                                      task probes 3x)
beta [1/m]             log-uniform, 10 .. 22.5        the stiffening rate: 15 1/m within a
                                                      factor 1.5 either way, which keeps the
                                                      hold (half the peak force) between 18
                                                      and 110 mm of squeeze (46 mm for liver)
mass m [kg]            uniform, 1.5 .. 2.5            the jaw and what moves with it: the
                                                      paper's 2 kg +-25 %
damping d [kg/s]       log-uniform, 0.25 .. 1         the paper's 0.5 kg/s within a factor 2
relaxation sum g_i     uniform, 0 .. 0.5              none to half of a held force shed (the
                                                      QLV default's 0.5 at the top), split
                                                      3 : 2 over the two Prony terms
tau scale              log-uniform, 0.5 .. 2          times the default tau = (0.5 s, 5 s)
=====================  =============================  ==========================================

The ranges are chosen, not fitted: they put the paper's liver at the centre (in log scale) and
keep every patient inside the validity of the model (a reachable hold, relaxation below the
elastic force). The controllers believe the nominal liver (m = 2 kg, d = 0.5 kg/s, alpha = 25 N,
beta = 15 1/m, exponential law) whatever the patient: a patient is an unknown tissue.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspsim.errors import ConfigError
from graspsim.params import TissueParams
from graspsim.presets import Scenario

POPULATION_SEED = 20261222
"""The seed the population is drawn with: the same patients for everyone, always."""

POPULATION_SIZE = 50
"""Patients in the full task."""

RANGES: dict[str, tuple[str, float, float]] = {
    "alpha": ("log", 12.5, 50.0),
    "beta": ("log", 10.0, 22.5),
    "mass": ("linear", 1.5, 2.5),
    "damping": ("log", 0.25, 1.0),
    "relaxation": ("linear", 0.0, 0.5),
    "tau_scale": ("log", 0.5, 2.0),
}
"""Per parameter: (spacing, low, high) of its independent distribution (the table above)."""

PRONY_SPLIT = (0.6, 0.4)
"""Shares of the relaxation sum over the two Prony terms (the QLV default's 0.3 : 0.2)."""
TAU = (0.5, 5.0)
"""The QLV default's relaxation times [s], scaled per patient."""


@dataclass(frozen=True)
class Patient:
    """One drawn tissue; ``index`` is its place in the population."""

    index: int
    alpha: float
    beta: float
    mass: float
    damping: float
    relaxation: float
    tau_scale: float

    def scenario(self, base: Scenario) -> Scenario:
        """``base`` with this patient as the plant (QLV on its jaw) and the nominal liver as the belief."""
        from graspsim.tissues.qlv import QLVParams

        jaw = TissueParams(mass=self.mass, damping=self.damping, alpha=self.alpha, beta=self.beta,
                           peak_force=base.tissue.peak_force)
        plant = QLVParams(alpha=self.alpha, beta=self.beta,
                          g=tuple(self.relaxation * s for s in PRONY_SPLIT),
                          tau=tuple(self.tau_scale * t for t in TAU))
        return Scenario(tissue=jaw, plant_tissue=plant, model=TissueParams(peak_force=base.tissue.peak_force),
                        weights=base.weights, reference_spec=base.reference_spec, conventions=base.conventions)

    def as_dict(self) -> dict:
        return {"patient": self.index, "alpha": self.alpha, "beta": self.beta, "mass": self.mass,
                "damping": self.damping, "relaxation": self.relaxation, "tau_scale": self.tau_scale}


def _draw(rng: np.random.Generator, spacing: str, lo: float, hi: float) -> float:
    u = float(rng.uniform())
    v = math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))) if spacing == "log" else lo + u * (hi - lo)
    return float(f"{v:.9g}")  # 9 significant digits, as every axis value enters a configuration


def population(size: int = POPULATION_SIZE, seed: int = POPULATION_SEED) -> tuple[Patient, ...]:
    """The first ``size`` patients of the population drawn with ``seed`` (a smaller size is a prefix
    of a larger one: patient i is the same whatever the size)."""
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ConfigError("population size", size, "allowed: an integer >= 1")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(size):
        values = {name: _draw(rng, *spec) for name, spec in RANGES.items()}
        out.append(Patient(index=i, **values))
    return tuple(out)
