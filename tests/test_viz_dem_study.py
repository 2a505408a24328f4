"""The DEM study's figure: one line per folder, one gain panel per ladder of two settings
or more (a ladder of one is left out)."""

import matplotlib

matplotlib.use("Agg")

import pandas as pd  # noqa: E402

from granular_hammer.viz import dem_study  # noqa: E402


def test_study_figure_draws_every_folder_and_each_ladder(tmp_path, monkeypatch):
    depths = pd.DataFrame({"k1": [0.026, 0.028], "k4": [0.027, 0.029], "ve63": [0.028, 0.030]},
                          index=pd.Index([1, 2], name="blow"))
    table = pd.DataFrame({"folder": ["k1", "k4", "ve63"],
                          "contact_law": ["hooke", "hooke", "hertz_viscoelastic"],
                          "normal_stiffness_n_m": [12000.0, 48000.0, float("nan")],
                          "young_modulus_pa": [float("nan"), float("nan"), 63e9]})
    ladders = {"hooke": {"stiffnesses": [12000.0, 48000.0], "gains_m": [0.004, 0.005],
                         "tolerance": 0.05, "common_blows": 2},
               "hertz_viscoelastic": {"stiffnesses": [63e9], "gains_m": [0.006],
                                      "tolerance": 0.05, "common_blows": 2}}
    drawn = {}
    real = dem_study.fixed_margins

    def keep(fig, **kw):
        drawn["axes"] = fig.axes
        real(fig, **kw)

    monkeypatch.setattr(dem_study, "fixed_margins", keep)
    path = dem_study.study_figure(depths, table, ladders, tmp_path / "study.png")
    assert path.stat().st_size > 10_000
    depth_axes, *gain_axes = drawn["axes"]
    assert [line.get_label() for line in depth_axes.get_lines()] == [
        "k1 (12000 N/m)", "k4 (48000 N/m)", "ve63 (63 GPa)"]
    assert [ax.get_title() for ax in gain_axes] == ["Hooke"]  # the Hertz ladder has one
    assert list(gain_axes[0].get_lines()[0].get_ydata()) == [4.0, 5.0]
