"""Installed-package hygiene: nothing is written into the package, and cold starts do not race.

The wheel itself (one top-level package, the MJCF as package data, both backends run from
outside the checkout) is built and exercised by ``.ci/run``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import graspsim
import graspsim.controllers
from graspsim import jitcache
from graspsim.plants.mujoco import default_mjcf

RUN = """
import numpy as np
from graspsim.controllers.estimation.state_ekf import ExtendedKalmanFilter
from graspsim.presets import Scenario
t = np.arange(2000) * 1e-4
xs, _ = ExtendedKalmanFilter(Scenario()).filter(1e-3 * np.sin(t), np.full(t.size, 5.0))
print(repr(float(xs[-1, 0])))
"""
"""A compiled, cached graspsim function: the state EKF's replay loop. It goes through the same cache
locator (:mod:`graspsim.jitcache`) as the closed loops and compiles cold in ~25 s, against ~90 s for
the first closed loop. The closed loops' cold start from an installed wheel, two processes at
once, is run by ``.ci/run``."""


def _package_files() -> set[tuple[str, float]]:
    dirs = {Path(graspsim.__file__).parent, Path(graspsim.controllers.__file__).parent}
    return {(str(p), p.stat().st_mtime) for d in dirs for p in d.rglob("*") if p.is_file() and "__pycache__" in p.parts
            and p.suffix in (".nbi", ".nbc", ".deps")}


def test_the_shipped_mjcf_is_package_data():
    path = default_mjcf()
    assert path.name == "grasper.xml" and path.is_file()
    assert path.parent.name == "mjcf"


def test_two_cold_processes_share_a_fresh_cache_and_write_nothing_into_the_package(tmp_path):
    """Two processes started at once on an empty cache directory both compile or load a cached
    function (:data:`RUN`), give the same number exactly, and the cache lands in the user
    directory, not the package; a third loads it and gives the same number."""
    before = _package_files()
    env = dict(os.environ, GRASPSIM_CACHE_DIR=str(tmp_path))
    procs = [subprocess.Popen([sys.executable, "-c", RUN], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
    js = [out.strip() for out, _ in outs]
    assert js[0] == js[1] and float(js[0]) > 0.0
    cached = list((tmp_path / "numba" / jitcache.source_digest()).rglob("*.nbi"))
    assert cached, "the compiled function was not cached in GRASPSIM_CACHE_DIR"
    assert _package_files() <= before, "a numba cache file was written inside the installed package"
    # a third process loads what the first two left, and computes the same number
    third = subprocess.run([sys.executable, "-c", RUN], env=env, capture_output=True, text=True, timeout=600)
    assert third.returncode == 0, third.stderr
    assert third.stdout.strip() == js[0]


def test_the_cache_directory_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPSIM_CACHE_DIR", str(tmp_path / "a"))
    assert jitcache.cache_root() == tmp_path / "a"
    monkeypatch.delenv("GRASPSIM_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jitcache.cache_root() == tmp_path / "xdg" / "graspsim"
    assert jitcache.numba_cache_dir().parent == tmp_path / "xdg" / "graspsim" / "numba"
