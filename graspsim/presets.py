"""The conventions the paper leaves open, as one record, and the ``paper`` preset (Sec. V).

The paper does not state its sample period, which state its cost integrates,
what a feedback controller measures, or whether its control term uses the
commanded or the applied force. Each is a named option here, recorded with
every result. The ``paper`` preset picks the values its numbers imply:

* ``sample_period = 1e-4`` s: at 1 ms the input-noise costs come out 6-10x the
  paper's; at 0.1 ms they match;
* ``cost_state = "measured"``: the position term of Eq. 4 uses the measured
  output y = h(x) + noise (Eq. 2-3: the output is the position; the velocity
  term uses the true velocity). Open loop under 5 % output noise then costs
  about (0.05 x 73.24 mm)^2 x 20 s = 2.69e-4, the paper's figure;
* ``cost_control = "applied"``: the control term uses the force actually
  applied (command + input noise, after the actuator limit): FLDB's 5 %
  input-noise cost, 3.77e-4, is its noise-free cost plus rho (2.5 N)^2 x 20 s;
* ``measurement = "position_velocity"``: feedback controllers receive position
  and velocity, each with output noise.

Truth and belief. A :class:`Scenario` holds the plant's tissue,
``tissue`` (the truth), and the controllers' model of it, ``model`` (the belief;
None: equal to the truth, the paper's case). The rule:

* **The task belongs to the truth.** The reference x_r (the hold at half the peak
  force is a position on the true tissue), u_r in the evaluated cost J (Eq. 4-5),
  Eq. 25's weight rho, the actuator limit (peak force) and the noise scales are
  the plant's: :attr:`Scenario.reference`, :meth:`Scenario.reference_samples`,
  :attr:`Scenario.task_weights`, :attr:`Scenario.actuator_limit`.
* **Controllers receive the task and their belief, never the truth.** They read
  the reference trajectory (x1r, x2r and its acceleration), the task's weights
  (rho resolved on the truth, :attr:`Scenario.task_weights`) and the actuator
  limit, and take their dynamics (m, d, alpha, beta) and their own u_r (Eq. 5 on
  the believed alpha, beta at the true x_r: :attr:`Scenario.belief_reference`)
  from :attr:`Scenario.belief`. FLDB, OLOPT, MPC, the feedforward and the EKF
  model the plant that way (the EKF also scales its assumed noise by the believed
  maximum position); PID models nothing. ``tests/test_mismatch.py`` fails if any
  controller's law or plan depends on the truth's parameters.
* The plant (``graspsim/plants``), the noise and the cost read ``tissue``.
* The laws are records of :mod:`graspsim.tissues`: the truth's ``plant_tissue``
  (:attr:`Scenario.plant_record`, dropped by :meth:`Scenario.for_controllers`), the
  belief's ``model_tissue`` (:attr:`Scenario.belief_record`, kept); None is the exponential
  law of ``tissue`` / ``belief``. Both are in :meth:`Scenario.as_dict`.

The belief's peak force is the actuator's, the truth's (the limit is part of the
task): a model given with another peak force takes the truth's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from graspsim import tissues
from graspsim.errors import ConfigError, require_choice, require_positive
from graspsim.noise import NoiseSpec, validate_seed
from graspsim.params import CostWeights, TissueParams
from graspsim.reference import Reference, ReferenceSpec, sampled_reference
from graspsim.tissues.base import TissueRecord

COST_STATES = ("measured", "true")
COST_CONTROLS = ("applied", "commanded")
MEASUREMENTS = ("position_velocity", "position")


@dataclass(frozen=True)
class Conventions:
    """Open conventions of the simulation and the cost."""

    sample_period: float = 1e-4
    """Period of control and of noise, in [s]; the control is held over it."""
    physics_step: float | None = None
    """Integration step in [s]; must divide ``sample_period`` exactly. None: the sample period."""
    cost_state: str = "measured"
    """Position term of J on the ``"measured"`` output or on the ``"true"`` state."""
    cost_control: str = "applied"
    """Control term of J on the ``"applied"`` force or on the ``"commanded"`` one."""
    measurement: str = "position_velocity"
    """What feedback controllers receive: ``"position_velocity"`` or ``"position"`` only."""
    runaway_position: float = 1.0
    """A run whose |x1| exceeds this, in [m], has diverged and stops with an error."""

    def __post_init__(self) -> None:
        require_positive("sample_period", self.sample_period)
        if self.physics_step is not None:
            require_positive("physics_step", self.physics_step)
        require_choice("cost_state", self.cost_state, COST_STATES)
        require_choice("cost_control", self.cost_control, COST_CONTROLS)
        require_choice("measurement", self.measurement, MEASUREMENTS)
        require_positive("runaway_position", self.runaway_position)
        _ = self.substeps

    @property
    def step(self) -> float:
        """The physics step in [s]."""
        return self.sample_period if self.physics_step is None else self.physics_step

    @property
    def substeps(self) -> int:
        """Physics steps per sample period (dm_control's ``compute_n_steps``): a whole number."""
        ratio = self.sample_period / self.step
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
            raise ConfigError(
                "physics_step",
                self.step,
                f"allowed: a step that divides sample_period = {self.sample_period:g} s a whole "
                f"number of times (the ratio is {ratio:.9g})",
            )
        return n


@dataclass(frozen=True)
class Scenario:
    """Everything one run needs but the controller and the backend."""

    tissue: TissueParams = field(default_factory=TissueParams)
    weights: CostWeights = field(default_factory=CostWeights)
    reference_spec: ReferenceSpec = field(default_factory=ReferenceSpec)
    conventions: Conventions = field(default_factory=Conventions)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    seed: int = 0
    model: TissueParams | None = None
    """The controllers' model of the tissue (their belief); None: the plant's ``tissue``."""
    plant_tissue: TissueRecord | None = None
    """The plant's tissue law (a :mod:`graspsim.tissues` record); None: the exponential law of
    ``tissue``'s alpha and beta (Eq. 1), the paper's 2-state plant. Only the plant reads it:
    the controllers get the scenario without it (:meth:`for_controllers`)."""
    model_tissue: TissueRecord | None = None
    """The controllers' tissue law (a :mod:`graspsim.tissues` record, the belief's as
    ``plant_tissue`` is the truth's); None: the exponential law of ``belief``'s alpha and beta.
    alpha and beta of a model that has them are the belief's (``--model-alpha``, ``--model-beta``).
    The controllers keep it (:meth:`for_controllers`); :attr:`belief_record` resolves it."""

    def __post_init__(self) -> None:
        validate_seed(self.seed)
        if self.model is not None:
            if not isinstance(self.model, TissueParams):
                raise ConfigError("model", self.model, "allowed: a TissueParams (the exponential model) or None")
            if self.model.peak_force != self.tissue.peak_force:  # the actuator limit is the task's
                object.__setattr__(self, "model", replace(self.model, peak_force=self.tissue.peak_force))
        self._check_record("plant_tissue", self.tissue, "", "tissue")
        self._check_record("model_tissue", self.belief, "model-", "model.tissue")

    def _check_record(self, attr: str, jaw: TissueParams, flag: str, where: str) -> None:
        rec = getattr(self, attr)
        if rec is None:
            return
        if not isinstance(rec, TissueRecord):
            raise ConfigError(attr, rec, "allowed: a graspsim.tissues record or None")
        # alpha and beta, where the model has them, are the scenario's (--alpha, --beta, [tissue];
        # the belief's --model-alpha, --model-beta): one number for the reference, the noise scales
        # and the plant, or for everything the controllers model
        for name in ("alpha", "beta"):
            if hasattr(rec, name) and getattr(rec, name) != getattr(jaw, name):
                raise ConfigError(
                    f"{where}.{rec.model}.{name}",
                    getattr(rec, name),
                    f"allowed: the scenario's {flag}{name} ({getattr(jaw, name):g}; set it by --{flag}{name})",
                )
        if rec.model == tissues.DEFAULT:
            object.__setattr__(self, attr, None)  # the paper's law, its 2-state fast path

    @property
    def plant_record(self) -> TissueRecord:
        """The plant's tissue record: ``plant_tissue``, or the exponential law of ``tissue``."""
        if self.plant_tissue is None:
            return self.tissue.law
        return self.plant_tissue

    @property
    def n_states(self) -> int:
        """Plant state dimension 2 + n_internal: (x1, x2, the tissue's internal states)."""
        return 2 + self.plant_record.n_internal

    def with_known_model(self) -> "Scenario":
        """This scenario with the controllers' model equal to the truth: the plant's law and values
        (a known-model baseline of ``graspsim mismatch``, ``@model=truth``)."""
        return replace(self, model=None, model_tissue=self.plant_tissue)

    def for_controllers(self) -> "Scenario":
        """This scenario without the plant's tissue record: what a controller is given."""
        return self if self.plant_tissue is None else replace(self, plant_tissue=None)

    @property
    def belief(self) -> TissueParams:
        """The tissue the controllers model: ``model``, or the truth when none is given."""
        return self.tissue if self.model is None else self.model

    @property
    def belief_record(self) -> TissueRecord:
        """The controllers' tissue law: ``model_tissue``, or the exponential law of ``belief``."""
        if self.model_tissue is None:
            return self.belief.law
        return self.model_tissue

    @property
    def mismatched(self) -> bool:
        """Whether the controllers' model differs from the plant's tissue (another law, or other values)."""
        return self.belief_record != self.plant_record or self.belief != self.tissue

    @property
    def task_weights(self) -> CostWeights:
        """The weights of J with rho resolved on the truth (Eq. 25): what controllers optimise."""
        return replace(self.weights, control=self.weights.rho(self.tissue))

    @property
    def actuator_limit(self) -> float:
        """|u| <= this, in [N]: the plant's peak force (part of the task)."""
        return self.tissue.peak_force

    @property
    def reference(self) -> Reference:
        """The task's reference on the truth: x_r and, for the evaluated J, u_r of the plant's tissue."""
        return Reference(self.reference_spec, self.tissue)

    @property
    def belief_reference(self) -> Reference:
        """The reference a controller plans on: the task's x_r, with u_r (Eq. 5) of its belief."""
        return Reference(self.reference_spec, self.tissue, None if self.model is None else self.belief)

    @property
    def n_samples(self) -> int:
        """Sample periods in [0, t_final): the run has this many control updates."""
        n = self.reference_spec.t_final / self.conventions.sample_period
        k = round(n)
        if abs(n - k) > 1e-9 * n:
            raise ConfigError(
                "sample_period",
                self.conventions.sample_period,
                f"allowed: a period that divides t_final = {self.reference_spec.t_final:g} s",
            )
        return k

    def reference_samples(self):
        """The reference at every sample time t_k, k = 0..N (:class:`ReferenceSamples`), cached."""
        return sampled_reference(self.reference_spec, self.tissue, self.n_samples, self.conventions.sample_period)

    def with_noise(self, input_pct: float, output_pct: float, seed: int | None = None) -> "Scenario":
        return replace(
            self, noise=NoiseSpec(input_pct, output_pct), seed=self.seed if seed is None else seed
        )

    def as_dict(self) -> dict:
        d = asdict(self)
        d["plant_tissue"] = self.plant_record.to_dict()
        d["model_tissue"] = self.belief_record.to_dict()  # the belief's law, resolved
        d["conventions"]["physics_step"] = self.conventions.step
        d["weights"]["control"] = self.weights.rho(self.tissue)
        d["model"] = asdict(self.belief)  # the belief, resolved: equal to "tissue" without a model
        return d


PRESETS: dict[str, Conventions] = {
    "paper": Conventions(),
    # The same with the 1 ms period an engineer might first reach for: shows what the period changes.
    "coarse": Conventions(sample_period=1e-3),
}


def preset(name: str) -> Conventions:
    """The conventions of a named preset."""
    require_choice("preset", name, tuple(PRESETS))
    return PRESETS[name]
