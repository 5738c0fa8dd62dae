"""The n-state plant x' = F(x, u; tissue) for any tissue model, in numpy, CasADi and numba.

State ``x = (p, v, z_1, ..., z_n)`` (n = ``tissue.n_internal``): jaw position p [m],
velocity v [m/s] and the model's internal states. The rates are

    p'   = v
    v'   = (u - d v - F(p, v, z)) / m                                     (Eq. 1-3)
    z_i' = internal_rate_i(p, v, z)

where F and internal_rate are the model's scalar functions (:mod:`graspsim.tissues.base`).
The jaw's mass m [kg] and damping d [kg/s] are the jaw's, not the tissue's, and are
passed apart from the tissue record (``graspsim.params.TissueParams`` holds them today).

* :func:`dynamics` evaluates the scalar functions on numpy values (a state of shape
  (nx,) or (nx, N));
* :func:`casadi_dynamics` evaluates the same functions on CasADi ``SX`` symbols;
* :func:`kernels` compiles them with numba into an in-place rate function and the
  classical RK4 step over the n-state plant (``work`` is caller-owned scratch, so the
  step allocates nothing); :func:`simulate` runs a force history with it.

The RK4 step is written once, :func:`scalar_rk4`, for every state size; the paper's plant
(:func:`graspsim.integrator.rk4_step`) is its exponential 2-state form. On the ``exponential``
model all three reproduce :func:`graspsim.tissues.exponential.dynamics` and the textbook RK4 of Eq. 3 bit
for bit (``tests/test_tissues.py``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import register_jitable
from numba.np.unsafe.ndarray import to_fixed_tuple

from graspsim.errors import ConfigError
from graspsim.tissues import model_of
from graspsim.tissues.base import TissueRecord, jaw_acceleration


def n_states(tissue: TissueRecord) -> int:
    """Plant state dimension 2 + n_internal."""
    return 2 + tissue.n_internal


def _check_state(x: np.ndarray, tissue: TissueRecord) -> None:
    if x.shape[0] != n_states(tissue):
        raise ConfigError(
            "x", tuple(x.shape), f"allowed: {n_states(tissue)} state rows for {tissue.model}"
        )


# ----------------------------------------------------------------------------- numpy


def force(x, tissue: TissueRecord):
    """Tissue force F(p, v, z) [N] at state ``x`` of shape (nx,) or (nx, N)."""
    x = np.asarray(x, dtype=float)
    _check_state(x, tissue)
    return model_of(tissue).force(x[0], x[1], x[2:], tissue.packed())


def dynamics(x, u, tissue: TissueRecord, *, mass: float, damping: float) -> np.ndarray:
    """x' = F(x, u; tissue) for numpy: ``x`` of shape (nx,) or (nx, N), returns the same shape.

    Args:
        x: plant state (p [m], v [m/s], z_1..z_n).
        u: actuator force [N], a scalar or shape (N,).
        tissue: the tissue's parameter record.
        mass: jaw mass m [kg].
        damping: jaw damping d [kg/s].
    """
    x = np.asarray(x, dtype=float)
    _check_state(x, tissue)
    model, prm = model_of(tissue), tissue.packed()
    p, v, z = x[0], x[1], x[2:]
    f = model.force(p, v, z, prm)
    rows = [v, jaw_acceleration(v, u, f, mass, damping)]
    rows += [model.internal_rate(i, p, v, z, prm) for i in range(tissue.n_internal)]
    return np.stack(np.broadcast_arrays(*rows))


# ----------------------------------------------------------------------------- CasADi


def casadi_rates(model, n_internal: int, x, u, prm, mass, damping):
    """x' of the n-state plant as a CasADi expression of the model's own scalar functions.

    Every argument but ``model`` (a :class:`~graspsim.tissues.base.TissueModel`) and
    ``n_internal`` may be a symbol: ``x`` (nx,) and ``prm`` (the packed parameter vector) are
    indexed, so a problem can take the tissue's parameters, the mass and the damping as
    parameters (``graspsim.controllers.optimal.transcription``) or as numbers (:func:`casadi_dynamics`).
    """
    import casadi as ca

    p, v, z = x[0], x[1], [x[2 + i] for i in range(n_internal)]
    with warnings.catch_warnings():
        # np.exp on a symbol follows CasADi's "legacy" rule: casadi.exp of the symbol (as tissue.py)
        warnings.simplefilter("ignore", FutureWarning)
        f = model.force(p, v, z, prm)
        rows = [v, jaw_acceleration(v, u, f, mass, damping)]
        rows += [model.internal_rate(i, p, v, z, prm) for i in range(n_internal)]
    return ca.vertcat(*rows)


def casadi_dynamics(tissue: TissueRecord, *, mass: float, damping: float):
    """The same x' as a CasADi ``Function('f', [x(nx), u(1)], [xdot(nx)])`` of the model's own functions."""
    import casadi as ca

    model, prm, nx = model_of(tissue), tissue.packed(), n_states(tissue)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u")
    xdot = casadi_rates(model, tissue.n_internal, x, u, prm, mass, damping)
    return ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])


def casadi_force(tissue: TissueRecord):
    """The tissue force as ``Function('force', [x(nx)], [F])``."""
    import casadi as ca

    model, prm = model_of(tissue), tissue.packed()
    x = ca.SX.sym("x", n_states(tissue))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        z = [x[2 + i] for i in range(tissue.n_internal)]
        f = model.force(x[0], x[1], z, prm)
    return ca.Function("force", [x], [f], ["x"], ["F"])


# ----------------------------------------------------------------------------- numba


class Kernels(NamedTuple):
    """The compiled n-state plant of one model.

    ``rates`` and ``rk4_step`` are ``register_jitable`` (for other compiled code, e.g. a
    closed loop); ``rates_njit`` and ``simulate_njit`` are ``njit`` entry points for Python.
    All four are specialised to one state size nx = 2 + n_internal.
    """

    rates: Callable
    """``rates(x, u, mass, damping, prm, out)``: writes x' into ``out`` (nx,)."""
    rk4_step: Callable
    """``rk4_step(x, u, h, mass, damping, prm, work)``: one RK4 step of length h [s] in place.
    The force ``u`` [N] is held over the step. The stages are scalars (``work``, (5, nx), is
    accepted and not used: see :func:`scalar_rk4`)."""
    rates_njit: Callable
    """``rates_njit(x, u, mass, damping, prm) -> x'`` (allocates its result)."""
    simulate_njit: Callable
    """``simulate_njit(x0, forces, h, substeps, mass, damping, prm) -> xs (N+1, nx)``."""


def _make_kernels(force_fn, rate_fn, n_internal: int) -> Kernels:
    # The state size is a compile-time constant of each kernel and z is handed to the model
    # as a fixed-size tuple, so the models' loops over len(z) and the loops here unroll
    # (with a run-time size the QLV step took 3x longer: tissues report).
    nx = 2 + n_internal

    @register_jitable(inline="always")
    def rates(x, u, mass, damping, prm, out):
        p = x[0]
        v = x[1]
        z = to_fixed_tuple(x[2:], n_internal)
        out[0] = v
        out[1] = jaw_acceleration(v, u, force_fn(p, v, z, prm), mass, damping)
        for i in range(n_internal):
            out[2 + i] = rate_fn(i, p, v, z, prm)

    rk4_step = scalar_rk4(force_fn, rate_fn, n_internal)

    @njit
    def rates_njit(x, u, mass, damping, prm):
        out = np.empty_like(x)
        rates(x, u, mass, damping, prm, out)
        return out

    @njit
    def simulate_njit(x0, forces, h, substeps, mass, damping, prm):
        xs = np.empty((forces.shape[0] + 1, nx))
        x = x0.copy()
        work = np.empty((5, nx))
        xs[0] = x
        for k in range(forces.shape[0]):
            for _ in range(substeps):
                rk4_step(x, forces[k], h, mass, damping, prm, work)
            xs[k + 1] = x
        return xs

    return Kernels(rates, rk4_step, rates_njit, simulate_njit)


def scalar_rk4(force_fn, rate_fn, n_internal: int, *, returning: bool = False) -> Callable:
    """The classical RK4 step of the n-state plant with every stage held in scalars: the one RK4
    of graspsim's plants, written once here for each state size.

    ``returning=False``: ``rk4_step(x, u, h, mass, damping, prm, work)``, in place on ``x``
    (the kernels'); ``returning=True``: ``rk4_step(x0, .., x{nx-1}, u, h, mass, damping, prm)``
    returns the new state as a tuple (:func:`graspsim.integrator.rk4_step`, the paper's 2-state
    plant and the EKFs' mean). The two run the same stage lines. :func:`graspsim.tissues.dispatch.rk4_step`
    is the run-time-size form for code compiled once for every model (the n-state EKF), in the
    same order and arithmetic.

    The source is written out for this state size (x0..x{nx-1}, one line a state and a
    stage), so the stages never touch memory: with the stages in rows of a scratch array,
    each stage's stores could alias ``prm`` and the state, so LLVM reloaded beta and p and
    evaluated the same exp(beta p) once per use (three a stage on ``qlv``, not one), and
    every row view of the scratch took an atomic reference count (16 a step): the 4-state
    closed loop took 2.0-2.8x the 2-state one. The arithmetic is the
    array version's, term for term (``x + 0.5 h k``, then ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``),
    so the states are the same to the bit (``tests/test_tissues.py``).
    """
    nx = 2 + n_internal

    # x' at one stage as a tuple (the model's functions inlined once here, as in ``rates``)
    zs = "".join(f"z{i}, " for i in range(n_internal))
    src = [f"def stage_rates(p, v, {zs}u, mass, damping, prm):",
           f"    z = ({zs})",
           "    return (v, jaw_acceleration(v, u, force_fn(p, v, z, prm), mass, damping), "
           + "".join(f"rate_fn({i}, p, v, z, prm), " for i in range(n_internal)) + ")",
           ""]

    def stage(tag: str, state: list[str]) -> list[str]:
        return ["    " + "".join(f"{tag}_{j}, " for j in range(nx))
                + f"= stage_rates({', '.join(state)}, u, mass, damping, prm)"]

    x = [f"x{j}" for j in range(nx)]
    if returning:
        src += [f"def rk4_step({', '.join(x)}, u, h, mass, damping, prm):"]
    else:
        src += ["def rk4_step(x, u, h, mass, damping, prm, work):"]
        src += [f"    x{j} = x[{j}]" for j in range(nx)]
    src += stage("k1", x)
    src += [f"    s{j} = x{j} + 0.5 * h * k1_{j}" for j in range(nx)]
    src += stage("k2", [f"s{j}" for j in range(nx)])
    src += [f"    t{j} = x{j} + 0.5 * h * k2_{j}" for j in range(nx)]
    src += stage("k3", [f"t{j}" for j in range(nx)])
    src += [f"    w{j} = x{j} + h * k3_{j}" for j in range(nx)]
    src += stage("k4", [f"w{j}" for j in range(nx)])
    final = [f"x{j} + h / 6.0 * (k1_{j} + 2.0 * k2_{j} + 2.0 * k3_{j} + k4_{j})" for j in range(nx)]
    if returning:
        src += [f"    return ({', '.join(final)},)"]
    else:
        src += [f"    x[{j}] = {final[j]}" for j in range(nx)]
    namespace = {"force_fn": force_fn, "rate_fn": rate_fn, "jaw_acceleration": jaw_acceleration}
    where = f"<graspsim.tissues.dynamics rk4_step nx={nx}{' returning' if returning else ''}>"
    code = compile("\n".join(src) + "\n", where, "exec")
    exec(code, namespace)  # noqa: S102 -- our own generated source, no input from outside
    namespace["stage_rates"] = register_jitable(inline="always")(namespace["stage_rates"])
    return register_jitable(inline="always")(namespace["rk4_step"])


_KERNELS: dict[tuple, Kernels] = {}


def kernels(tissue: TissueRecord) -> Kernels:
    """The compiled plant of ``tissue``'s model and state size, built once per process.

    The kernels are specialised to the state size 2 + n_internal: their ``x`` and ``work``
    must have that many columns (:func:`simulate` checks).
    """
    model = model_of(tissue)
    key = (model.name, model.force, model.internal_rate, tissue.n_internal)
    if key not in _KERNELS:
        _KERNELS[key] = _make_kernels(model.force, model.internal_rate, tissue.n_internal)
    return _KERNELS[key]


def simulate(
    tissue: TissueRecord,
    forces,
    *,
    h: float,
    mass: float,
    damping: float,
    x0=None,
    substeps: int = 1,
) -> np.ndarray:
    """RK4 of the n-state plant under a force history held over each sample.

    Args:
        tissue: the tissue's parameter record.
        forces: (N,) actuator force [N] of each sample, held over its ``substeps`` RK4 steps.
        h: RK4 step [s]; a sample lasts ``substeps * h``.
        mass: jaw mass m [kg].
        damping: jaw damping d [kg/s].
        x0: (nx,) initial state; default the tissue at rest at p = 0.
        substeps: RK4 steps per sample.

    Returns:
        (N+1, nx) states at the sample instants, the first being ``x0``.
    """
    x0 = tissue.rest_state() if x0 is None else np.asarray(x0, dtype=float)
    _check_state(x0, tissue)
    k = kernels(tissue)
    return k.simulate_njit(
        np.ascontiguousarray(x0, dtype=np.float64),
        np.ascontiguousarray(forces, dtype=np.float64),
        float(h),
        int(substeps),
        float(mass),
        float(damping),
        tissue.packed(),
    )
