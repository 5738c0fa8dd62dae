"""rerun recordings of rollouts: the one module of graspsim that imports ``rerun``.

Every run goes on the ``time`` timeline (seconds of simulated time) under
``/<condition>/<controller>/``:

==========================  ==========================================================
``position``                true jaw position x1 [m]
``reference``               reference position x1r [m]
``measurement``             measured position y1 [m] (with output noise)
``velocity``                true velocity x2 [m/s]
``velocity_reference``      x2r [m/s]
``velocity_measurement``    measured velocity y2 [m/s] (if the sensor measures it)
``commanded_force``         u_cmd [N]
``applied_force``           u applied (command + input noise, after the limit) [N]
``jaw``, ``tissue``         3-D boxes: the jaw at x1, the tissue between the jaw and the anvil
``config``                  the run's resolved configuration (static text)
==========================  ==========================================================

Scalars go in with rerun's columnar API (:func:`rerun.send_columns`), one call
per series, so a 200,000-sample run is logged in well under a second; the boxes
are decimated to about 50 frames per second of simulated time.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path
from typing import Mapping

import numpy as np
import rerun as rr

TIMELINE = "time"
BOX_RATE_HZ = 50.0
"""Frames per simulated second of the 3-D boxes."""
ANVIL = 0.1
"""Position of the fixed jaw (anvil) in [m]: the tissue is drawn between the jaw and it."""
JAW_HALF = (0.004, 0.015, 0.015)
"""Half sizes (x, y, z) of the jaw box in [m]."""


class Recorder:
    """A rerun recording written to ``path`` (.rrd); log rollouts one at a time, then close."""

    def __init__(self, path: str | Path, *, application_id: str = "graspsim") -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application_id, recording_id=str(uuid.uuid4()))
        self.rec.save(str(self.path))
        self._lane = 0

    def log_rollout(self, condition: str, controller: str, rollout, *, stride: int = 1) -> None:
        """Log one rollout under ``/<condition>/<controller>``, every ``stride``-th sample."""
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
        ]
        if np.all(np.isfinite(rollout.y[:, 1])):
            series.append(("velocity_measurement", t_in, rollout.y[:, 1][::stride]))
        for name, t, v in series:
            self.rec.send_columns(
                f"{base}/{name}",
                indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))],
                columns=rr.Scalars.columns(scalars=np.asarray(v, dtype=float)),
            )
        self._log_boxes(base, rollout)
        self.rec.log(f"{base}/config", rr.TextDocument(json.dumps(rollout.config, indent=1, default=_plain),
                                                      media_type="text/plain"), static=True)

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
        """Flush and finalize the file (its footer), so it can be read at once."""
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


def read_series(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(time [s], values) of one scalar series of a recording, read back with rerun's chunk API."""
    from rerun.chunk import RrdReader

    ts, vs = [], []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != entity:
            continue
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


def entity_paths(path: str | Path) -> list[str]:
    """Every entity path in a recording."""
    from rerun.chunk import RrdReader

    return sorted({c.entity_path for c in RrdReader(str(path)).stream()})


def viewer_command(path: str | Path) -> list[str]:
    """The command that opens ``path`` in the rerun viewer shipped with rerun-sdk."""
    import sys

    return [sys.executable, "-m", "rerun", str(path)]


def _clean(name: str) -> str:
    return str(name).strip("/").replace(" ", "_")


def _plain(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
