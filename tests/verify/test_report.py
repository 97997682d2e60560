"""The report's plots: the path of every case against the reference, 3-D or in the x-z plane."""

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from modelgen.verify.report import _draw_paths, _path_plot  # noqa: E402

T = np.linspace(0.0, 10.0, 50)


def _signals(ref: np.ndarray, run: np.ndarray) -> dict:
    return {"run": {"t": T, "x": run, "xr": ref}}


@pytest.mark.parametrize(
    ("names", "plane"), [(["x", "y", "z", "u"], False), (["x", "z", "u"], True)]
)
def test_a_path_is_drawn_in_3d_or_in_the_x_z_plane_depth_down(names, plane, tmp_path):
    ref = np.zeros((len(T), len(names)))
    (out,) = _path_plot("s", names, _signals(ref, ref + 0.1), tmp_path, plt)
    assert out == "s-path.png" and (tmp_path / out).stat().st_size > 0
    fig = plt.figure()
    ax = fig.add_subplot() if plane else fig.add_subplot(projection="3d")
    axes = ["x", "z"] if plane else ["x", "y", "z"]
    _draw_paths(ax, axes, [names.index(v) for v in axes], _signals(ref, ref + 0.1))
    depth = ax.get_ylim() if plane else ax.get_zlim()
    assert depth[0] > depth[1]  # z grows downwards
    assert (ax.get_ylabel() if plane else ax.get_zlabel()) == "z [m] (down)"
    plt.close(fig)


def test_a_model_without_both_x_and_z_draws_no_path(tmp_path):
    for names in (["p", "q"], ["x", "y", "u", "v"]):
        ref = np.zeros((len(T), len(names)))
        assert _path_plot("s", names, _signals(ref, ref), tmp_path, plt) == []


def test_a_diverging_run_is_cut_at_three_times_the_reference_with_a_gap():
    ref = np.column_stack([np.cos(T), 0.4 * np.sin(T)])
    run = ref.copy()
    run[20:30, 1] = 5.0  # leaves the 3 m box for ten samples, then comes back
    fig, ax = plt.subplots()
    lim = _draw_paths(ax, ["x", "z"], [0, 1], _signals(ref, run))
    assert lim == 3.0
    drawn = ax.lines[1].get_xydata()
    assert np.isnan(drawn[20:30]).all() and np.isfinite(drawn[:20]).all()
    np.testing.assert_array_equal(drawn[30:], run[30:])  # joined again after the gap
    assert [ln.get_label() for ln in ax.lines] == ["reference", "run"]
    plt.close(fig)


def test_a_case_whose_kind_draws_its_own_figures_gets_no_generic_sta_plot(tmp_path):
    """Controller.figures is the one declaration: a kind drawing none (the default) gets the
    generic STA plot of its sta block; a kind drawing its own gets only those."""
    from types import SimpleNamespace

    from modelgen.verify.report import _kind_figures, _sta_plots, kind_figures

    own = {
        "file": "mine",
        "title": "own",
        "panels": [{"ylabel": "y", "series": [("a", T, T, "-")]}],
    }
    setup = SimpleNamespace(
        cases=[
            SimpleNamespace(name="plain", controller=SimpleNamespace(figures=lambda sig: [])),
            SimpleNamespace(name="drawn", controller=SimpleNamespace(figures=lambda sig: [own])),
        ]
    )
    run = {
        "t": T,
        "x": np.zeros((len(T), 2)),
        "xr": np.zeros((len(T), 2)),
        "blocks": {"sta": np.zeros((len(T), 2))},
    }
    signals = {"plain": run, "drawn": run}
    specs = kind_figures(setup, signals)
    assert specs == {"drawn": [own]}
    assert _sta_plots("s", set(specs), ["x", "xd"], signals, tmp_path, plt) == ["s-sta-plain.png"]
    assert _kind_figures("s", specs, tmp_path, plt) == ["s-mine-drawn.png"]
