"""The closed loop compiled: measurement, law, actuator and plant at every sample without Python.

One loop body (:func:`_make_segment`, with the measurement and the divergence checks of
:mod:`graspsim.loopbody`, shared with the plain loop and the dm_control task) is compiled once per plant: for the ODE
with :func:`graspsim.plants.ode.ode_sample_step` (the paper's 2-state plant) or the
n-state step of a tissue model (:func:`graspsim.plants.ode.tissue_sample_step`), for
MuJoCo with :func:`graspsim.plants.native.mujoco_sample_step` (any tissue: its
internal states ride in ``d.act``). The state ``x`` is (x1, x2, z_1..z_n). Both call the same law
functions as the plain loop of :mod:`graspsim.runner` (:mod:`graspsim.controllers.core.laws`),
so the two paths compute the same numbers; ``tests/test_runner.py`` checks it.
The loops release the GIL (``nogil``), so runs in threads run in parallel.
"""

from __future__ import annotations

from numba import njit

from graspsim import jitcache
from graspsim.controllers.core.laws import evaluate
from graspsim.loopbody import OK, command_diverged, measure, state_diverged
from graspsim.plants.ode import ode_sample_step

__all__ = ["OK", "ode_segment", "mujoco_segment", "tissue_segment", "segment_for"]


jitcache.install()  # compiled loops cached in the user cache directory, keyed by their sources


def _make_segment(sample_step):
    def segment(kind, lp, ls, table, k0, k1, x, w, vp, vv, measure_velocity, runaway, plant,
                xs, ys, us, uas):
        """Run samples k0..k1-1 from state ``x`` (updated in place); fill the output arrays.

        Returns OK, or the sample index at which the state or the command left the
        finite range (|x1| > runaway, NaN, inf).
        """
        for k in range(k0, k1):
            y1, y2 = measure(x[0], x[1], vp[k], vv[k], measure_velocity)
            u = evaluate(kind, lp, ls, table[k], y1, y2)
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


ode_segment = njit(cache=True, nogil=True)(_make_segment(ode_sample_step))
"""The compiled loop on the analytic plant."""


def mujoco_segment():
    """The compiled loop on MuJoCo (imported on first use: it loads the MuJoCo library)."""
    from graspsim.plants.native import mujoco_sample_step

    global _mujoco_segment
    if _mujoco_segment is None:
        _mujoco_segment = njit(cache=True, nogil=True)(_make_segment(mujoco_sample_step))
    return _mujoco_segment


_mujoco_segment = None


_tissue_segments: dict = {}


def tissue_segment(kernel, key: str):
    """The compiled loop on the n-state ODE plant whose sample step is ``kernel``, one per step.

    ``key`` names the step's code identically in every process: numba keys a cached closure
    by a pickle of its cells, which differs between processes for the models' compiled
    closures (every process compiled the QLV loop again, 2 min); the key replaces that hash.
    """
    if kernel not in _tissue_segments:
        import hashlib

        disp = njit(cache=True, nogil=True)(_make_segment(kernel))
        cache = getattr(disp, "_cache", None)
        if cache is not None and hasattr(cache, "_index_key"):
            code = hashlib.sha256(disp.py_func.__code__.co_code).hexdigest()

            def _index_key(sig, codegen):
                return (sig, codegen.magic_tuple(), (code, key))

            cache._index_key = _index_key
        _tissue_segments[kernel] = disp
    return _tissue_segments[kernel]


def segment_for(kind: str, plant=None):
    """The compiled loop for a plant's sample step (:meth:`PlantBackend.compiled_step`).

    ``"ode-tissue"`` needs the ``plant`` itself: its ``kernel`` is the model's sample step.
    """
    if kind == "ode":
        return ode_segment
    if kind == "ode-tissue":
        return tissue_segment(plant.kernel, plant.kernel_key)
    if kind == "mujoco":
        return mujoco_segment()
    raise ValueError(f"unknown compiled plant step {kind!r}; allowed: 'ode', 'ode-tissue', 'mujoco'")
