"""rerun recordings of rollouts: the one module of graspsim that imports ``rerun``.

Every run goes on the ``time`` timeline (seconds of simulated time) under
``/<condition>/<controller>/``:

=============================  =======================================================
``position``                   true jaw position x1 [m]
``reference``                  reference position x1r [m]
``measurement``                measured position y1 [m] (with output noise)
``velocity``                   true velocity x2 [m/s]
``velocity_reference``         x2r [m/s]
``velocity_measurement``       measured velocity y2 [m/s] (if the sensor measures it)
``commanded_force``            u_cmd [N]
``applied_force``              u applied (command + input noise, after the limit) [N]
``reference_force``            u_r of Eq. 5 [N]
``cost/{total,position,...}``  J of Eq. 4 accumulated up to t (the run's convention) and its parts,
                               at :data:`COST_RATE_HZ` and at t_f (where it is J)
``jaw``, ``tissue``            3-D boxes: the jaw at x1, the tissue between the jaw and the anvil
``config``                     the run's resolved configuration (static text)
=============================  =======================================================

A controller that re-plans (MPC, :meth:`Controller.trace`) adds its plans:

=============================  =======================================================
``plan/position``              x1 [m] each plan predicted over the part of it that was applied,
                               at its mesh times (beside ``position``: expected against happened)
``plan/trajectory``            at each re-plan time t_c, the whole predicted x1 over [t_c, t_c + t_p]
                               as a 3-D line in the plane (x: time ahead in units of
                               :data:`PLAN_TIME_UNIT`, z: position in mm); ``plan/actual`` and
                               ``plan/reference``, logged at t_c too: what then happened, what
                               was asked; ``plan/now``: the jaw at the time cursor in that plane
=============================  =======================================================

and, if it estimates the state with the EKF, the filter's estimate x_hat_{k|k} at every
sample with its +-2 sigma band, ``estimate/{position,velocity}[_low,_high]`` [m, m/s]. An adaptive
controller (``fldb-adaptive``) adds what it learns of the tissue, ``tissue/{alpha,beta}`` with
``_low``/``_high`` (+-2 sigma) and ``_true`` (the plant's value) [N, 1/m], replayed by the
estimator's own functions (:func:`~graspsim.controllers.estimation.identification.replay`). The
estimate is replayed from the recorded measurements and commands by the filter's own
functions (:func:`~graspsim.controllers.estimation.state_ekf.filter_record`): the same numbers the loop had.

Every recording ships its default layout (:func:`layout`, :func:`blueprint`): one tab per
condition; per controller a position panel (position, reference, measurement, plan), a
force panel (command, applied, u_r), the estimate panels and the plan view; per condition
the cost accumulating over time and the 3-D jaw and tissue.

Scalars go in with rerun's columnar API (:func:`rerun.send_columns`), one call per series,
so a 200,000-sample run is logged in well under a second; the boxes are decimated to about
50 frames per second of simulated time and at most ``max_plans`` plans are drawn.
"""

from __future__ import annotations

import json
import re
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

APPLICATION_ID = "graspsim"
TIMELINE = "time"
BOX_RATE_HZ = 50.0
"""Frames per simulated second of the 3-D boxes (and of the plan view's marker)."""
ANVIL = 0.1
"""Position of the fixed jaw (anvil) in [m]: the tissue is drawn between the jaw and it."""
JAW_HALF = (0.004, 0.015, 0.015)
"""Half sizes (x, y, z) of the jaw box in [m]."""
PLAN_TIME_UNIT = 0.01
"""One unit along x of the plan view, in [s] of time ahead of the plan."""
PLAN_POSITION_UNIT = 1e-3
"""One unit along z of the plan view, in [m] of jaw position (mm)."""
COST_RATE_HZ = 100.0
"""Samples per simulated second of the accumulating cost (and its last value, J)."""
MAX_PLANS = 1000
"""Default cap on the plans drawn per run (evenly spaced); keeps a 1 ms re-planning run small."""

_STYLE = {  # entity leaf -> (legend name, RGB, line width)
    "position": ("true x1", (40, 40, 40), 1.5),
    "reference": ("reference x1r", (60, 160, 60), 1.5),
    "measurement": ("measured y1", (170, 170, 170), 0.5),
    "plan/position": ("planned x1", (200, 90, 20), 1.5),
    "commanded_force": ("commanded u", (40, 90, 200), 1.0),
    "applied_force": ("applied u", (170, 170, 170), 0.5),
    "reference_force": ("u_r", (60, 160, 60), 1.5),
    "velocity": ("true x2", (40, 40, 40), 1.5),
    "estimate/position": ("estimate x1", (150, 40, 160), 1.5),
    "estimate/position_low": ("x1 - 2 sigma", (200, 150, 210), 0.75),
    "estimate/position_high": ("x1 + 2 sigma", (200, 150, 210), 0.75),
    "estimate/velocity": ("estimate x2", (150, 40, 160), 1.5),
    "estimate/velocity_low": ("x2 - 2 sigma", (200, 150, 210), 0.75),
    "estimate/velocity_high": ("x2 + 2 sigma", (200, 150, 210), 0.75),
    "tissue/alpha": ("estimate alpha", (200, 60, 40), 1.5),
    "tissue/alpha_low": ("alpha - 2 sigma", (230, 160, 150), 0.75),
    "tissue/alpha_high": ("alpha + 2 sigma", (230, 160, 150), 0.75),
    "tissue/alpha_true": ("true alpha", (40, 40, 40), 1.0),
    "tissue/beta": ("estimate beta", (200, 60, 40), 1.5),
    "tissue/beta_low": ("beta - 2 sigma", (230, 160, 150), 0.75),
    "tissue/beta_high": ("beta + 2 sigma", (230, 160, 150), 0.75),
    "tissue/beta_true": ("true beta", (40, 40, 40), 1.0),
}


# --------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class RunEntry:
    """One logged run: where it is and what it has."""

    condition: str
    controller: str
    plans: bool = False
    estimate: bool = False
    plan_extent: tuple[float, float] = (100.0, 50.0)
    """Largest (time ahead, position) of the plan view in its units: where its camera looks."""
    tissue_estimate: bool = False
    """The run has an online estimate of the tissue (``tissue/alpha``, ``tissue/beta``)."""

    @property
    def base(self) -> str:
        return f"/{_clean(self.condition)}/{_clean(self.controller)}"


@dataclass(frozen=True)
class Panel:
    """One view of the layout: ``kind`` is ``"timeseries"`` or ``"spatial3d"``."""

    kind: str
    name: str
    origin: str
    contents: tuple[str, ...]
    extent: tuple[float, float] | None = None
    """For the plan view: (x, z) extent of its content, which the camera frames."""


def layout(runs: Sequence[RunEntry]) -> dict[str, list[list[Panel]]]:
    """The default layout: ``{condition: [column, ...]}``, a column a list of panels.

    One column per controller (position; force; estimate x1 and x2 with +-2 sigma if the run
    has an estimate; the plan view if it has plans), then one with the cost of every
    controller of the condition accumulating over time and the 3-D jaw and tissue.
    """
    out: dict[str, list[list[Panel]]] = {}
    for cond in dict.fromkeys(r.condition for r in runs):
        these = [r for r in runs if r.condition == cond]
        columns = []
        for r in these:
            b, who = r.base, r.controller
            pos = [f"{b}/position", f"{b}/reference", f"{b}/measurement"] + ([f"{b}/plan/position"] if r.plans else [])
            col = [
                Panel("timeseries", f"{who}: position [m]", b, tuple(pos)),
                Panel("timeseries", f"{who}: force [N]", b,
                      (f"{b}/commanded_force", f"{b}/applied_force", f"{b}/reference_force")),
            ]
            if r.estimate:
                col.append(Panel("timeseries", f"{who}: estimate of x1 +-2 sigma [m]", b,
                                 (f"{b}/position", f"{b}/estimate/position",
                                  f"{b}/estimate/position_low", f"{b}/estimate/position_high")))
                col.append(Panel("timeseries", f"{who}: estimate of x2 +-2 sigma [m/s]", b,
                                 (f"{b}/velocity", f"{b}/estimate/velocity",
                                  f"{b}/estimate/velocity_low", f"{b}/estimate/velocity_high")))
            if r.tissue_estimate:
                for name, unit in (("alpha", "N"), ("beta", "1/m")):
                    col.append(Panel("timeseries", f"{who}: estimate of {name} +-2 sigma [{unit}]", b,
                                     tuple(f"{b}/tissue/{name}{x}" for x in ("", "_low", "_high", "_true"))))
            if r.plans:
                col.append(Panel("spatial3d", f"{who}: plan at the cursor (x: time ahead [10 ms], z: x1 [mm])",
                                 f"{b}/plan",
                                 tuple(f"{b}/plan/{n}" for n in ("trajectory", "actual", "reference", "now")),
                                 extent=r.plan_extent))
            columns.append(col)
        columns.append([
            Panel("timeseries", f"{cond}: cost J accumulated", f"/{_clean(cond)}",
                  tuple(f"{r.base}/cost/total" for r in these)),
            Panel("spatial3d", f"{cond}: jaw and tissue", "/",
                  tuple(p for r in these for p in (f"{r.base}/jaw", f"{r.base}/tissue"))),
        ])
        out[cond] = columns
    return out


def blueprint(runs: Sequence[RunEntry]) -> rrb.Blueprint:
    """The rerun blueprint of :func:`layout`: a tab per condition, a column per controller."""
    tabs = []
    for cond, columns in layout(runs).items():
        cols = [rrb.Vertical(*[_view(p) for p in col]) for col in columns]
        tabs.append(rrb.Horizontal(*cols, name=cond))
    root = tabs[0] if len(tabs) == 1 else rrb.Tabs(*tabs)
    return rrb.Blueprint(root, collapse_panels=False)


def _view(p: Panel):
    if p.kind == "timeseries":
        return rrb.TimeSeriesView(name=p.name, origin=p.origin, contents=list(p.contents))
    if p.extent is not None:  # the plan plane y = 0: look at it from -y, z up, framing its extent
        cx, cz = 0.5 * p.extent[0], 0.5 * p.extent[1]
        eye = rrb.EyeControls3D(position=(cx, -1.6 * max(p.extent), cz), look_target=(cx, 0.0, cz),
                                eye_up=(0.0, 0.0, 1.0))
        return rrb.Spatial3DView(name=p.name, origin=p.origin, contents=list(p.contents), eye_controls=eye)
    return rrb.Spatial3DView(name=p.name, origin=p.origin, contents=list(p.contents))


def describe(runs: Sequence[RunEntry]) -> str:
    """The layout as text (what ``graspsim view --dry-run`` prints)."""
    lines = []
    for cond, columns in layout(runs).items():
        lines.append(f"tab {cond}")
        for col in columns:
            for p in col:
                lines.append(f"  {p.kind:10s} {p.name}")
                lines.extend(f"               {c}" for c in p.contents)
    return "\n".join(lines)


def runs_in(path: str | Path) -> list[RunEntry]:
    """The runs of a recording, found from its entity paths (``<base>/position`` marks a run)."""
    paths = set(entity_paths(path))
    out = []
    for p in sorted(paths):
        parts = p.strip("/").split("/")
        if len(parts) == 3 and parts[2] == "position":
            base = f"/{parts[0]}/{parts[1]}"
            out.append(RunEntry(parts[0], parts[1], plans=f"{base}/plan/trajectory" in paths,
                                estimate=f"{base}/estimate/position" in paths,
                                tissue_estimate=f"{base}/tissue/alpha" in paths))
    return out


# --------------------------------------------------------------------------- writing
class Recorder:
    """A rerun recording written to ``path`` (.rrd); log rollouts one at a time, then close.

    ``close`` sends the default blueprint of every logged run, so it is in the file.
    """

    def __init__(self, path: str | Path, *, application_id: str = APPLICATION_ID) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application_id, recording_id=str(uuid.uuid4()))
        self.rec.save(str(self.path))
        self._lane = 0
        self.runs: list[RunEntry] = []
        self._closed = False

    def log_rollout(self, condition: str, controller: str, rollout, *, stride: int = 1,
                    max_plans: int = MAX_PLANS) -> None:
        """Log one rollout under ``/<condition>/<controller>``, every ``stride``-th sample.

        At most ``max_plans`` of its plans are drawn (every plan when there are no more).
        """
        base = f"/{_clean(condition)}/{_clean(controller)}"
        stride = max(1, int(stride))
        n = rollout.u_cmd.shape[0]
        t_state = rollout.t[: n + 1][::stride]
        t_in = rollout.t[:n][::stride]
        series = [
            ("position", t_state, rollout.x[: n + 1, 0][::stride]),
            ("reference", t_state, rollout.x_ref[: n + 1, 0][::stride]),
            ("velocity", t_state, rollout.x[: n + 1, 1][::stride]),
            ("velocity_reference", t_state, rollout.x_ref[: n + 1, 1][::stride]),
            ("measurement", t_in, rollout.y[:, 0][::stride]),
            ("commanded_force", t_in, rollout.u_cmd[::stride]),
            ("applied_force", t_in, rollout.u_applied[::stride]),
            ("reference_force", t_in, rollout.u_ref[::stride]),
        ]
        if np.all(np.isfinite(rollout.y[:, 1])):
            series.append(("velocity_measurement", t_in, rollout.y[:, 1][::stride]))
        # J(t) is an integral, smooth at COST_RATE_HZ; its last sample is J itself
        dt = float(rollout.t[1] - rollout.t[0])
        kc = np.arange(0, n + 1, max(stride, int(round(1.0 / (COST_RATE_HZ * dt)))))
        kc = kc if kc[-1] == n else np.append(kc, n)
        for part, j in running_cost(rollout).items():
            series.append((f"cost/{part}", rollout.t[kc], j[kc]))
        trace = getattr(rollout, "trace", None) or {}
        has_estimate = "ekf_params" in trace
        if has_estimate:
            xs, ps = estimates(rollout)
            for i, name in enumerate(("position", "velocity")):
                band = 2.0 * np.sqrt(np.maximum(ps[:, i, i], 0.0))
                series += [
                    (f"estimate/{name}", t_in, xs[:, i][::stride]),
                    (f"estimate/{name}_low", t_in, (xs[:, i] - band)[::stride]),
                    (f"estimate/{name}_high", t_in, (xs[:, i] + band)[::stride]),
                ]
        has_tissue = "estimator_params" in trace
        if has_tissue:
            series += _tissue_series(rollout, trace, t_in, stride)
        for name, t, v in series:
            self._scalars(f"{base}/{name}", t, v)
        has_plans = "plan_state" in trace and len(trace["plan_state"]) > 0
        extent = RunEntry.plan_extent
        if has_plans:
            extent = self._log_plans(base, rollout, trace, max_plans=max_plans)
        for leaf, (label, rgb, width) in _STYLE.items():
            if any(name == leaf for name, _, _ in series):
                self.rec.log(f"{base}/{leaf}", rr.SeriesLines(names=label, colors=[rgb], widths=width), static=True)
        self.rec.log(f"{base}/cost/total", rr.SeriesLines(names=_clean(controller), widths=1.5), static=True)
        self._log_boxes(base, rollout)
        self.rec.log(f"{base}/config", rr.TextDocument(json.dumps(rollout.config, indent=1, default=_plain),
                                                      media_type="text/plain"), static=True)
        self.runs.append(RunEntry(_clean(condition), _clean(controller), plans=has_plans, estimate=has_estimate,
                                  plan_extent=extent, tissue_estimate=has_tissue))

    def _scalars(self, entity: str, t: np.ndarray, v: np.ndarray) -> None:
        self.rec.send_columns(
            entity,
            indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))],
            columns=rr.Scalars.columns(scalars=np.asarray(v, dtype=float)),
        )

    def _log_plans(self, base: str, rollout, trace: Mapping[str, np.ndarray], *, max_plans: int) -> tuple[float, float]:
        """The plans kept by the controller, at most ``max_plans`` of them, each at its own t_c.

        Returns the (x, z) extent of the plan view, for its camera.
        """
        dt = float(rollout.t[1] - rollout.t[0])
        n = rollout.u_cmd.shape[0]
        index = np.asarray(trace["plan_index"])
        states = np.asarray(trace["plan_state"])  # (Q, K+1, 3): t, x1, x2 at the mesh
        every = max(1, -(-len(index) // max(1, int(max_plans))))
        pick = np.arange(0, len(index), every)
        plan_time = np.asarray(trace["plan_time"])
        t_c = plan_time[index[pick]]
        # the applied part of each plan, to the next re-plan (or the end of the run)
        t_next = np.append(plan_time[1:], rollout.t[n])[index[pick]]
        pt, pv, strips, actual, ref = [], [], [], [], []
        for q, tc, tn in zip(pick, t_c, t_next):
            tm, x1 = states[q, :, 0], states[q, :, 1]
            applied = tm <= tn + 0.5 * dt
            pt.append(tm[applied])
            pv.append(x1[applied])
            tau = (tm - tc) / PLAN_TIME_UNIT
            strips.append(np.column_stack([tau, np.zeros_like(tau), x1 / PLAN_POSITION_UNIT]))
            k = np.rint(tm / dt).astype(np.int64)
            k = k[k <= n]
            tau_k = (rollout.t[k] - tc) / PLAN_TIME_UNIT
            actual.append(np.column_stack([tau_k, np.zeros_like(tau_k), rollout.x[k, 0] / PLAN_POSITION_UNIT]))
            ref.append(np.column_stack([tau_k, np.zeros_like(tau_k), rollout.x_ref[k, 0] / PLAN_POSITION_UNIT]))
        self._scalars(f"{base}/plan/position", np.concatenate(pt), np.concatenate(pv))
        idx = [rr.TimeColumn(TIMELINE, duration=np.asarray(t_c, dtype=float))]
        for name, lines in (("trajectory", strips), ("actual", actual), ("reference", ref)):
            self.rec.send_columns(f"{base}/plan/{name}", indexes=idx, columns=rr.LineStrips3D.columns(strips=lines))
        self.rec.log(f"{base}/plan", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        colors = {"trajectory": ((200, 90, 20), 0.4), "actual": ((40, 40, 40), 0.25),
                  "reference": ((60, 160, 60), 0.25)}
        for name, (rgb, radius) in colors.items():
            self.rec.log(f"{base}/plan/{name}",
                         rr.LineStrips3D.from_fields(colors=[rgb], radii=radius, labels=[name], show_labels=False),
                         static=True)
        # the jaw at the cursor, in the plane of the latest plan
        step = max(1, int(round(1.0 / (BOX_RATE_HZ * dt))))
        tb = rollout.t[: n + 1 : step]
        latest = t_c[np.clip(np.searchsorted(t_c, tb + 0.5 * dt, side="right") - 1, 0, None)]
        now = np.column_stack([(tb - latest) / PLAN_TIME_UNIT, np.zeros_like(tb),
                               rollout.x[: n + 1 : step, 0] / PLAN_POSITION_UNIT])
        self.rec.send_columns(f"{base}/plan/now", indexes=[rr.TimeColumn(TIMELINE, duration=tb)],
                              columns=rr.Points3D.columns(positions=now))
        self.rec.log(f"{base}/plan/now", rr.Points3D.from_fields(colors=[(40, 40, 40)], radii=1.0), static=True)
        horizon = float(np.max(states[:, -1, 0] - states[:, 0, 0])) / PLAN_TIME_UNIT
        return horizon, float(max(np.max(rollout.x[:, 0]), np.max(states[:, :, 1]))) / PLAN_POSITION_UNIT

    def _log_boxes(self, base: str, rollout) -> None:
        dt = float(rollout.t[1] - rollout.t[0]) if rollout.t.shape[0] > 1 else 1.0
        step = max(1, int(round(1.0 / (BOX_RATE_HZ * dt))))
        t = rollout.t[::step]
        p = rollout.x[::step, 0]
        y = 0.04 * self._lane  # each run on its own lane, so several can be seen side by side
        self._lane += 1
        k = t.shape[0]
        jaw_c = np.column_stack([p - JAW_HALF[0], np.full(k, y), np.zeros(k)])
        tissue_len = np.clip(ANVIL - p, 1e-4, None)
        tissue_c = np.column_stack([p + tissue_len / 2, np.full(k, y), np.zeros(k)])
        tissue_h = np.column_stack([tissue_len / 2, np.full(k, 0.012), np.full(k, 0.012)])
        idx = [rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))]
        self.rec.send_columns(f"{base}/jaw", indexes=idx, columns=rr.Boxes3D.columns(
            centers=jaw_c, half_sizes=np.tile(JAW_HALF, (k, 1))))
        self.rec.send_columns(f"{base}/tissue", indexes=idx, columns=rr.Boxes3D.columns(
            centers=tissue_c, half_sizes=tissue_h))
        self.rec.log(f"{base}/jaw", rr.Boxes3D.from_fields(colors=[(90, 90, 200)]), static=True)
        self.rec.log(f"{base}/tissue", rr.Boxes3D.from_fields(colors=[(220, 120, 120, 160)]), static=True)

    def close(self) -> None:
        """Send the default blueprint, flush and finalize the file (its footer), so it can be read at once."""
        if self._closed:
            return
        self._closed = True
        if self.runs:
            self.rec.send_blueprint(blueprint(self.runs), make_active=True, make_default=True)
        with self.rec:  # exiting the context finalizes file sinks (rerun 0.41)
            pass
        self.rec.disconnect()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def save_rollouts(path: str | Path, rollouts: Mapping[tuple[str, str], object], *, stride: int = 1) -> Path:
    """Write ``{(condition, controller): Rollout}`` to the recording ``path`` (.rrd)."""
    with Recorder(path) as rec:
        for (condition, controller), r in rollouts.items():
            rec.log_rollout(condition, controller, r, stride=stride)
    return Path(path)


# --------------------------------------------------------------------------- derived series
def running_cost(rollout) -> dict[str, np.ndarray]:
    """J of Eq. 4 accumulated to each sample time (N+1,), under the run's own conventions."""
    from graspsim.cost import running_cost as accumulate
    from graspsim.params import CostWeights, TissueParams

    sc = rollout.config["scenario"]
    conv = sc["conventions"]
    n = rollout.u_cmd.shape[0]
    x1 = rollout.y[:, 0] if rollout.cost_convention == "measured" else rollout.x[:n, 0]
    u = rollout.u_applied if conv["cost_control"] == "applied" else rollout.u_cmd
    return accumulate(
        x1 - rollout.x_ref[:n, 0], rollout.x[:n, 1] - rollout.x_ref[:n, 1], u - rollout.u_ref,
        sample_period=float(conv["sample_period"]), weights=CostWeights(**sc["weights"]),
        tissue=TissueParams(**sc["tissue"]),
    )


def _tissue_series(rollout, trace, t_in, stride) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """An adaptive controller's alpha and beta with +-2 sigma and the truth, per logged sample."""
    from graspsim.controllers.estimation.identification import replay

    rep = replay(trace["estimator_params"], trace["estimator_initial"], rollout.y, rollout.u_cmd)
    truth = rollout.config["scenario"]["tissue"]
    out = []
    for i, name in enumerate(("alpha", "beta")):
        e = rep["estimate"][:, i]
        band = 2.0 * np.sqrt(np.maximum(rep["covariance"][:, i, i], 0.0))
        out += [(f"tissue/{name}", t_in, e[::stride]), (f"tissue/{name}_low", t_in, (e - band)[::stride]),
                (f"tissue/{name}_high", t_in, (e + band)[::stride]),
                (f"tissue/{name}_true", t_in, np.full(t_in.shape, float(truth[name])))]
    return out


def estimates(rollout) -> tuple[np.ndarray, np.ndarray]:
    """The controller's EKF estimate x_hat_{k|k} (N, 2) and covariance P_{k|k} (N, 2, 2) per sample."""
    from graspsim.controllers.estimation.state_ekf import filter_record

    tr = rollout.trace
    return filter_record(tr["ekf_params"], tr["ekf_initial_state"], rollout.y[:, 0], rollout.u_cmd,
                         rollout.y[:, 1])


# --------------------------------------------------------------------------- reading back
def _chunks(path: str | Path, entity: str | None = None, *, store: str = "recording"):
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    entries = reader.recordings() if store == "recording" else reader.blueprints()
    for entry in entries:
        for chunk in reader.stream(store=entry):
            if entity is None or chunk.entity_path == entity:
                yield chunk


def read_series(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(time [s], values) of one scalar series of a recording, read back with rerun's chunk API."""
    ts, vs = [], []
    for chunk in _chunks(path, entity):
        rb = chunk.to_record_batch()
        names = rb.schema.names
        if TIMELINE not in names or "Scalars:scalars" not in names:
            continue
        ts.append(rb.column(TIMELINE).cast("int64").to_numpy() * 1e-9)
        vs.append(np.asarray(rb.column("Scalars:scalars").flatten().to_numpy(), dtype=float))
    if not ts:
        raise KeyError(f"no scalar series {entity!r} in {path}")
    t = np.concatenate(ts)
    v = np.concatenate(vs)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def read_strips(path: str | Path, entity: str) -> list[tuple[float, np.ndarray]]:
    """[(time [s], points (M, 3)), ...] of a LineStrips3D entity (one strip per time), sorted by time."""
    out = []
    for chunk in _chunks(path, entity):
        rb = chunk.to_record_batch()
        col = "LineStrips3D:strips"
        if TIMELINE not in rb.schema.names or col not in rb.schema.names:
            continue
        times = rb.column(TIMELINE).cast("int64").to_numpy() * 1e-9
        for t, strips in zip(times, rb.column(col).to_pylist()):
            if strips:
                out.append((float(t), np.asarray(strips[0], dtype=float).reshape(-1, 3)))
    out.sort(key=lambda p: p[0])
    return out


def read_blueprint(path: str | Path) -> list[dict[str, Any]]:
    """The views of the recording's blueprint: ``{"kind", "name", "origin", "contents"}`` each."""
    views: dict[str, dict[str, Any]] = {}
    for chunk in _chunks(path, store="blueprint"):
        ent = chunk.entity_path
        if not ent.startswith("/view/"):
            continue
        rb = chunk.to_record_batch()
        key = ent.split("/")[2]
        v = views.setdefault(key, {"kind": None, "name": None, "origin": None, "contents": []})
        for col, field_ in (("ViewBlueprint:class_identifier", "kind"), ("ViewBlueprint:display_name", "name"),
                            ("ViewBlueprint:space_origin", "origin")):
            if col in rb.schema.names:
                v[field_] = rb.column(col).to_pylist()[-1][0]
        if "ViewContents:query" in rb.schema.names:
            v["contents"] = list(rb.column("ViewContents:query").to_pylist()[-1])
    return list(views.values())


def entity_paths(path: str | Path) -> list[str]:
    """Every entity path in a recording."""
    return sorted({c.entity_path for c in _chunks(path)})


# --------------------------------------------------------------------------- viewing
def has_blueprint(path: str | Path) -> bool:
    """True if the recording carries a blueprint of its own."""
    from rerun.chunk import RrdReader

    return bool(RrdReader(str(path)).blueprints())


def application_id(path: str | Path) -> str:
    """The application id of the recording's first store (a blueprint applies to one id)."""
    from rerun.chunk import RrdReader

    recs = RrdReader(str(path)).recordings()
    return recs[0].application_id if recs else APPLICATION_ID


def save_blueprint(path: str | Path, runs: Sequence[RunEntry], *, application_id: str = APPLICATION_ID) -> Path:
    """Write the layout of ``runs`` as a rerun blueprint file (.rbl)."""
    blueprint(runs).save(application_id, str(path))
    return Path(path)


def viewer_command(path: str | Path, blueprint_file: str | Path | None = None) -> list[str]:
    """The command that opens ``path`` (and a blueprint file) in the viewer shipped with rerun-sdk."""
    cmd = [sys.executable, "-m", "rerun", str(path)]
    if blueprint_file is not None:
        cmd.append(str(blueprint_file))
    return cmd


def _clean(name: str) -> str:
    """One entity-path part: characters rerun would escape (and '/') become '_'."""
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", str(name).strip("/"))


def _plain(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
