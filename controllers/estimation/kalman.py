"""The Kalman measurement update of every EKF in graspsim: one scalar measurement of one state.

Each filter (the 2-state and n-state state EKFs of :mod:`graspsim.controllers.estimation.state_ekf`,
the joint EKF of :mod:`graspsim.controllers.estimation.joint_ekf`) measures components of its
state, y = x_i + v with independent noises, so a vector update is a sequence of scalar ones
(the same posterior as the joint update). This is that update, written once, on a flat array
that holds the mean, the covariance and a scratch row, compiled into every caller.
"""

from __future__ import annotations

from numba.extending import register_jitable


@register_jitable(inline="always")
def scalar_update(s, xo, po, stride, n, i, y, r, ro):
    """Correct the mean ``s[xo:xo+n]`` and the covariance P (``s[po + a * stride + b]``) with the
    measurement y = x_i + noise of variance ``r``, in place.

    With the row c = P[i, :] (copied to ``s[ro:ro+n]``) and S = P_ii + r: K = c / S,
    x <- x + K (y - x_i), P <- P - K c^T, computed on the upper triangle and mirrored so that P
    stays exactly symmetric. Nothing is done unless S > 0 (a NaN or zero innovation variance).
    """
    S = s[po + i * stride + i] + r
    if not (S > 0.0):
        return
    e = y - s[xo + i]
    for j in range(n):
        s[ro + j] = s[po + i * stride + j]
    for a in range(n):
        k = s[ro + a] / S  # P_ai = P_ia before the update (P is symmetric)
        s[xo + a] = s[xo + a] + k * e
        for j in range(a, n):
            v = s[po + a * stride + j] - k * s[ro + j]
            s[po + a * stride + j] = v
            s[po + j * stride + a] = v
