"""The figures: PNG files of the size their figsize x dpi gives, and the plotted data is the data given
(read back from the matplotlib figure objects, caught as they are saved) and the results file's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.figure
import matplotlib.image
import numpy as np
import pytest

from graspsim.cli import main
from graspsim.presets import Scenario
from graspsim.reference import ReferenceSpec
from graspsim.viz import figures

DPI = 110
"""The figures' dpi (every savefig in graspsim.viz.figures); the size in pixels is figsize x dpi."""

SHORT = ["--hold-start", "0.5", "--hold-end", "1.0", "--ramp-down-end", "1.5", "--corner-width", "0.1",
         "--t-final", "2.0", "--sample-period", "1e-3"]


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels of a PNG, from its IHDR header, after checking the signature."""
    raw = path.read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert raw[12:16] == b"IHDR"
    return int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")


def assert_png(path: Path, width_in: float, height_in: float) -> np.ndarray:
    """A PNG of figsize x dpi pixels (+-1 for rounding), decoded by matplotlib to the same shape, not blank."""
    w, h = png_size(path)
    assert abs(w - width_in * DPI) <= 1 and abs(h - height_in * DPI) <= 1, (path.name, w, h)
    img = matplotlib.image.imread(path)
    assert img.shape[:2] == (h, w)
    assert np.ptp(img[..., :3]) > 0.5, f"{path.name} is blank"  # black axes on white
    return img


@pytest.fixture
def saved(monkeypatch):
    """Every figure saved while the fixture is active, by file name (the object, before it is closed)."""
    caught: dict[str, matplotlib.figure.Figure] = {}
    real = matplotlib.figure.Figure.savefig

    def spy(self, fname, *args, **kw):
        caught[Path(fname).name] = self
        return real(self, fname, *args, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    return caught


def test_condition_figure_plots_the_given_traces(tmp_path, saved):
    """Figs. 3-5: each controller's line is its trace in mm, mm/s and N; the reference dashed."""
    t = np.linspace(0.0, 2.0, 201)
    traces = {"pid": {"t": t, "x1": 0.04 * np.sin(t), "x2": 0.04 * np.cos(t), "u": 25 + np.sin(3 * t)},
              "fldb": {"t": t, "x1": 0.03 * t, "x2": 0.03 + 0 * t, "u": 20 + t}}
    ref = {"t": t, "x1r": 0.02 * t, "x2r": 0.02 + 0 * t, "ur": 10 + t}
    path = tmp_path / "fig3.png"
    figures.figure_condition(traces, ref, path, title="x", costs={"pid": 1.5e-3, "fldb": 2.5e-4})
    assert_png(path, 10, 8.5)
    fig = saved["fig3.png"]
    ax = fig.axes
    for row, (key, scale) in enumerate((("x1", 1e3), ("x2", 1e3), ("u", 1.0))):
        lines = ax[row].get_lines()
        assert len(lines) == 3  # two controllers and the reference
        for line, name in zip(lines, traces):
            np.testing.assert_array_equal(line.get_xdata(), t)
            np.testing.assert_allclose(line.get_ydata(), traces[name][key] * scale, rtol=1e-15)
        np.testing.assert_allclose(lines[2].get_ydata(), ref[key + "r"] * scale, rtol=1e-15)
        assert lines[2].get_linestyle() == "--"
    labels = [t.get_text() for t in ax[0].get_legend().get_texts()]
    assert any("J=1.500e-03" in lab for lab in labels) and any("J=2.500e-04" in lab for lab in labels)


def test_tissue_figure_is_the_force_law_and_the_reference(tmp_path, saved):
    """Fig. 2: the force line is alpha (e^(beta p) - 1) from 0 to 50 N at 73.24 mm; the hold line at 25 N."""
    sc = Scenario()
    path = tmp_path / "fig2.png"
    figures.figure_tissue_reference(sc, path)
    assert_png(path, 13, 3.6)
    ax = saved["fig2.png"].axes
    force = ax[0].get_lines()[0]
    p_mm, f = np.asarray(force.get_xdata()), np.asarray(force.get_ydata())
    np.testing.assert_allclose(f, 25.0 * np.expm1(15.0 * p_mm * 1e-3), rtol=1e-12)  # Eq. 1, liver
    assert f[0] == 0.0 and f[-1] == pytest.approx(50.0, rel=1e-12)
    assert ax[0].get_lines()[1].get_ydata()[0] == pytest.approx(25.0)  # 50 % of the peak (Sec. II-B)
    x1r = np.asarray(ax[1].get_lines()[0].get_ydata())
    assert x1r.max() == pytest.approx(np.log(2.0) / 15.0 * 1e3, rel=1e-12)  # the hold, 46.21 mm


def test_mpc_study_figure_shows_the_results_file(tmp_path, saved, capsys):
    """`graspsim mpc-study` in this process: its figure's points are the results.json numbers, the
    mean J per (condition, t_a) and the median solve time in ms, at the results' t_p."""
    out = tmp_path / "mpc"
    assert main(["mpc-study", "--prediction-horizons", "0.5", "--applied-horizons", "0.1,0.5", "--conditions",
                 "none,input", "--seeds", "2", "--reference", "", "--workers", "1", "--out", str(out),
                 "--no-progress", "--codegen", "off", *SHORT]) == 0  # the same numbers; no compile here
    capsys.readouterr()
    info = json.loads((out / "results.json").read_text())
    for conv in ("measured", "true"):
        conds = list(dict.fromkeys(p["condition"] for p in info[conv]["points"]))
        assert_png(out / f"mpc_study_{conv}.png", 5 * len(conds), 7)
        fig = saved[f"mpc_study_{conv}.png"]
        axes = np.array(fig.axes[: 2 * len(conds)]).reshape(2, len(conds))
        seen = 0
        for k, cond in enumerate(conds):
            assert axes[0, k].get_title() == cond
            bars = {c.get_label(): c for c in axes[0, k].containers}
            solve_lines = axes[1, k].get_lines()
            tas = sorted({p["applied_horizon"] for p in info[conv]["points"] if p["condition"] == cond})
            for i, ta in enumerate(tas):
                row = sorted((p for p in info[conv]["points"] if p["condition"] == cond and p["applied_horizon"] == ta),
                             key=lambda p: p["prediction_horizon"])
                data = bars[f"t_a = {ta:g} s"].lines[0]
                np.testing.assert_array_equal(data.get_xdata(), [p["prediction_horizon"] for p in row])
                np.testing.assert_array_equal(data.get_ydata(), [p["mean"] for p in row])
                np.testing.assert_allclose(solve_lines[i].get_ydata(), [p["solve_median_s"] * 1e3 for p in row],
                                           rtol=1e-15)
                seen += len(row)
        assert seen == len(info[conv]["points"]) == 4


def test_reproduce_figures_are_pngs_of_their_size_and_show_the_results(tmp_path, saved, capsys):
    """`graspsim reproduce` in this process on a 2-s grasp: Figs. 2-5 and the map are PNGs of their
    figsize; the legend of each condition figure gives each controller's J of results.json's seed."""
    out = tmp_path / "rep"
    names = ["pid", "fldb"]
    assert main(["reproduce", "--controllers", ",".join(names), "--seeds", "1", "--map-seeds", "2",
                 "--map-input-noise", "0,5", "--map-output-noise", "0,5", "--workers", "1", "--out", str(out),
                 "--no-progress", *SHORT]) == 0
    capsys.readouterr()
    assert_png(out / "fig2_tissue_reference.png", 13, 3.6)
    for f in ("fig3_input_noise.png", "fig4_output_noise.png", "fig5_input_output_noise.png"):
        assert_png(out / f, 10, 8.5)
    w, h = png_size(out / "fig6_map_measured.png")
    assert h == round(4 * DPI) and w % round(4.2 * DPI) in (0, 1) and w >= 2 * round(4.2 * DPI), (w, h)
    info = json.loads((out / "results.json").read_text())
    table = info["table"]["measured"]
    for cond, fname in (("input", "fig3_input_noise.png"), ("output", "fig4_output_noise.png")):
        fig = saved[fname]
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        for n in names:
            j = table[cond]["controllers"][n]["mean"]  # one seed: the mean is that seed's J
            assert any(f"J={j:.3e}" in lab for lab in labels), (cond, n, j, labels)
        ref_line = fig.axes[0].get_lines()[-1]
        sc = Scenario(reference_spec=ReferenceSpec(hold_start=0.5, hold_end=1.0, ramp_down_end=1.5,
                                                   corner_width=0.1, t_final=2.0))
        x1r, _, _ = sc.reference.evaluate(np.asarray(ref_line.get_xdata()))
        np.testing.assert_allclose(ref_line.get_ydata(), x1r * 1e3, rtol=1e-12, atol=1e-12)
