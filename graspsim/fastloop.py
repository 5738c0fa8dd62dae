"""The closed loop compiled: measurement, law, actuator and plant at every sample without Python.

One loop body (:func:`_make_segment`, with the measurement and the divergence checks of
:mod:`graspsim.loopbody`, shared with the plain loop and the dm_control task) is compiled once per
plant and law kind: for the ODE with :func:`graspsim.plants.ode.ode_sample_step` (the paper's
2-state plant) or the n-state step of a tissue model (:func:`graspsim.plants.ode.tissue_sample_step`),
for MuJoCo with :func:`graspsim.plants.native.mujoco_sample_step` (any tissue: its internal states
ride in ``d.act``), each with one law of :data:`graspsim.controllers.core.laws.LAWS`. The state
``x`` is (x1, x2, z_1..z_n). Both loops call the same law functions
(:mod:`graspsim.controllers.core.laws`), so the two paths compute the same numbers;
``tests/test_runner.py`` checks it.

A segment holds one law, not the dispatch over all of them, so that a loop compiles only the law
it runs, not the estimators of the adaptive laws (``graspsim run --controller fldb`` on a cold cache:
104 s with every law in its loop, 22 s with its own). The
loops release the GIL (``nogil``), so runs in threads run in parallel.
"""

from __future__ import annotations

from numba import njit

from graspsim import jitcache
from graspsim.controllers.core.laws import KINDS, LAWS, UNKNOWN_KIND
from graspsim.loopbody import OK, command_diverged, measure, state_diverged
from graspsim.plants.ode import ode_sample_step

__all__ = ["OK", "OTHER_KIND", "segment", "segment_for"]

OTHER_KIND = "a compiled segment was handed a law kind other than its own"
"""The error of a segment handed another law's parameters (one constant string: see
:data:`graspsim.controllers.core.laws.UNKNOWN_KIND`)."""


jitcache.install()  # compiled loops cached in the user cache directory, keyed by their sources


def _make_segment(sample_step, law_kind, law):
    def segment(kind, lp, ls, table, k0, k1, x, w, vp, vv, measure_velocity, runaway, plant,
                xs, ys, us, uas):
        """Run samples k0..k1-1 from state ``x`` (updated in place); fill the output arrays.

        Returns OK, or the sample index at which the state or the command left the
        finite range (|x1| > runaway, NaN, inf).
        """
        if kind != law_kind:
            raise ValueError(OTHER_KIND)
        for k in range(k0, k1):
            y1, y2 = measure(x[0], x[1], vp[k], vv[k], measure_velocity)
            u = law(lp, ls, table[k], y1, y2)
            ys[k, 0] = y1
            ys[k, 1] = y2
            us[k] = u
            if command_diverged(u):
                return k
            uas[k] = sample_step(plant, u + w[k], x)
            for j in range(x.shape[0]):  # (x1, x2, the tissue's internal states)
                xs[k + 1, j] = x[j]
            if state_diverged(x, runaway):
                return k + 1
        return OK

    return segment


_segments: dict = {}


def segment(sample_step, step_key: str, law_kind: int):
    """The compiled loop of the plant step ``sample_step`` with the law ``law_kind``, one per pair.

    ``step_key`` names the step's code identically in every process: numba keys a cached closure
    by a pickle of its cells, which differs between processes for the tissue models' compiled
    closures (every process compiled the QLV loop again, 2 min); the key (the step's and the
    law's names) replaces that hash.

    Raises:
        ValueError: ``law_kind`` is not a law of :data:`~graspsim.controllers.core.laws.LAWS`.
    """
    if law_kind not in LAWS:
        raise ValueError(f"{UNKNOWN_KIND} (got {law_kind!r})")
    k = int(law_kind)
    if (sample_step, k) not in _segments:
        import hashlib

        disp = njit(cache=True, nogil=True)(_make_segment(sample_step, k, LAWS[k][1]))
        cache = getattr(disp, "_cache", None)
        if cache is not None and hasattr(cache, "_index_key"):
            code = hashlib.sha256(disp.py_func.__code__.co_code).hexdigest()
            name = (code, step_key, KINDS[k])

            def _index_key(sig, codegen):
                return (sig, codegen.magic_tuple(), name)

            cache._index_key = _index_key
        _segments[(sample_step, k)] = disp
    return _segments[(sample_step, k)]


def segment_for(kind: str, plant=None, *, law: int):
    """The compiled loop of a plant's sample step (:meth:`PlantBackend.compiled_step`) and a law kind.

    ``"ode-tissue"`` needs the ``plant`` itself: its ``kernel`` is the model's sample step.

    Raises:
        ValueError: an unknown plant step or law kind, naming what is allowed.
    """
    if kind == "ode":
        return segment(ode_sample_step, "ode", law)
    if kind == "ode-tissue":
        return segment(plant.kernel, plant.kernel_key, law)
    if kind == "mujoco":
        from graspsim.plants.native import mujoco_sample_step  # loads the MuJoCo library

        return segment(mujoco_sample_step, "mujoco", law)
    raise ValueError(f"unknown compiled plant step {kind!r}; allowed: 'ode', 'ode-tissue', 'mujoco'")
