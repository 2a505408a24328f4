"""The stiffness study's measures (dem.convergence) on folders made by hand: gains over
the common blows, rebound, the force-based K_z, the verdict and the rigid-limit
extrapolation, each against a value computed here independently."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from granular_hammer.dem import convergence, early_stop

RHO, D = 1500.0, 0.016
M_I, M_H, H = 0.010, 0.020, 0.06  # impactor, hammer [kg], drop height [m]
V_I = math.sqrt(2 * 9.81 * H) * M_H / (M_I + M_H)  # the hammer's momentum shared


def _folder(root, name, k_n, depths, deepest, force, resettled=True, after_stop=None,
            modulus=None, law="hertz"):
    """A campaign folder of one series, as the runner writes it (only what is read)."""
    folder = root / name
    state_dir = folder / "state" / "s"
    state_dir.mkdir(parents=True)
    n = len(depths)
    state = {"series": "s", "surface_m": 0.1, "tip0_z_m": 0.1 - 0.024, "depths_m": depths,
             "deepest_m": deepest, "force_at_deepest_n": force, "energy_check": [1.0] * n,
             "penetration_seconds": [0.004] * n, "rest_shift_m": [None, 3e-6] * (n // 2),
             "wall_clock_s": [10.0 * k_n / 12000] * n, "blow_seconds": [0.05] * n,
             "settings": {"material": {"normal_stiffness_n_m": k_n}, "relaxation_time_s": 0.0},
             "bed_info": {"resettled_from": {"bed": "x"}} if resettled else {},
             "impact_velocity_m_s": V_I}
    if after_stop is not None:
        state["depth_after_stop_m"] = after_stop
    if modulus is not None:  # Hertz contacts (k_n then only the pour's)
        state["settings"]["material"].update(contact_law=law, young_modulus_pa=modulus)
    (state_dir / "state.json").write_text(json.dumps(state))
    pd.DataFrame([{"experiment_id": "s", "impactor_diameter_m": D, "bulk_density_kg_m3": RHO,
                   "impactor_mass_kg": M_I, "hammer_mass_kg": M_H, "drop_height_m": H}]
                 ).to_csv(folder / "experiments.csv", index=False)
    return folder


def _series(gain, n=6, rebound=2e-4):
    z = 0.024 + gain * np.sqrt(np.arange(1, n + 1) / n)
    return list(z), list(z + rebound)


def test_table_reads_gains_rebound_and_force_based_kz_as_computed_by_hand(tmp_path):
    z, deep = _series(0.010, rebound=2e-3)  # every late blow bounces: force reading
    force = [0.5] * 6
    soft = _folder(tmp_path, "soft", 12000.0, z, deep, force, resettled=False)
    z2, deep2 = _series(0.011, n=8)
    stiff = _folder(tmp_path, "stiff", 48000.0, z2, deep2, [0.6] * 8)
    table = convergence.study_table([stiff, soft])
    assert list(table["folder"]) == ["soft", "stiff"]  # by stiffness
    row = table.set_index("folder")
    assert (row["common_blows"] == 6).all()
    assert row.loc["soft", "gain_m"] == pytest.approx(0.010, abs=1e-15)
    assert row.loc["stiff", "gain_m"] == pytest.approx(z2[5] - 0.024, abs=1e-15)
    # late blows: the last third (blows 5-6 of 6): rebound 0.2 mm, set from the depths
    sets = np.diff(z)[-2:]
    assert row.loc["soft", "median_set_m"] == pytest.approx(np.median(sets), rel=1e-12)
    assert row.loc["soft", "median_rebound_m"] == pytest.approx(2e-3, rel=1e-9)
    assert row.loc["soft", "median_rebound_over_set"] == pytest.approx(
        np.median(2e-3 / sets), rel=1e-9)
    k_z = 0.5 / (RHO * 9.81 * D * np.asarray(deep[-2:]) ** 2)
    assert row.loc["soft", "median_k_z_force"] == pytest.approx(np.median(k_z), rel=1e-12)
    assert row.loc["soft", "force_blows"] == 2 and row.loc["soft", "energy_blows"] == 0
    assert math.isnan(row.loc["soft", "median_k_z_energy"])
    assert row.loc["soft", "max_rest_shift_m"] == pytest.approx(3e-6)
    assert not row.loc["soft", "resettled"] and row.loc["stiff", "resettled"]
    assert row.loc["stiff", "wall_s_per_blow"] == pytest.approx(40.0)
    assert "| `soft` | 12000 | 6 | 10.00 |" in convergence.study_markdown(table)
    # the stiff folder's own last third (int(8 / 3) = 2 blows: 7-8) is read past the
    # common blows
    sets2 = np.diff(z2)[-2:]
    assert row.loc["stiff", "own_late_blows"] == "7-8"
    assert row.loc["stiff", "own_median_rebound_over_set"] == pytest.approx(
        np.median(2e-4 / sets2), rel=1e-9)
    assert row.loc["soft", "own_late_blows"] == "5-6"
    assert row.loc["soft", "own_median_rebound_over_set"] == pytest.approx(
        row.loc["soft", "median_rebound_over_set"], rel=1e-15)
    assert f"| {np.median(2e-4 / sets2):.2f} (7-8) |" in convergence.study_markdown(table)


def test_a_blow_that_does_not_bounce_is_read_by_its_energy_not_its_resting_force(tmp_path):
    """Without rebound the deepest point is the rest, where the grains hold only the
    impactor's weight: the force there is no resistance, the energy balance is."""
    z, deep = _series(0.010, n=9, rebound=1e-5)  # rebound far below the sets
    weight = (M_I + M_H) * 9.81
    # and after the first stop the tip was at most 1 um above its rest
    after = [{"2.5 ms": depth - 1e-6, "5 ms": depth} for depth in z]
    plastic = _folder(tmp_path, "plastic", 1536000.0, z, deep, [weight] * 9, after_stop=after)
    row = convergence.study_table([plastic]).iloc[0]
    assert row["force_blows"] == 0 and math.isnan(row["median_k_z_force"])
    # without that record the energy balance cannot be shown to apply: no reading
    unknown = _folder(tmp_path, "unknown", 1536000.0, z, deep, [weight] * 9)
    assert convergence.study_table([unknown]).iloc[0]["unread_blows"] == 3
    # by hand: the blow's energy, hammer and impactor sharing its momentum, plus the
    # weight's work over the set, against the integral of rho g d z^2 over the set
    depths = np.asarray(z)
    expected = []
    for k in (6, 7, 8):  # the late third of 9 blows
        dz = depths[k] - depths[k - 1]
        energy = 0.5 * (M_I + M_H) * V_I**2 + (M_I + M_H) * 9.81 * dz
        integral = RHO * 9.81 * D * (depths[k] ** 3 - depths[k - 1] ** 3) / 3
        expected.append(energy / integral)
    assert row["energy_blows"] == 3
    assert row["median_k_z_energy"] == pytest.approx(np.median(expected), rel=1e-12)
    assert "| - | " in convergence.study_markdown(convergence.study_table([plastic]))


def test_a_blow_that_rose_after_its_first_stop_by_more_than_its_set_is_not_read(tmp_path):
    """Resting at its deepest point does not make a blow plastic: where the tip was
    above its rest after the first stop by more than the set (it rose and fell back),
    neither the force at rest nor the energy balance reads its resistance."""
    z, deep = _series(0.010, n=9, rebound=0.0)
    sets = np.diff(np.r_[0.024, z])
    # blows 7 and 9: 2 sets above the rest 2.5 ms after the first stop; blow 8: half a set
    after = [None] * 6 + [{"2.5 ms": z[6] - 2 * sets[6], "5 ms": z[6]},
                          {"2.5 ms": z[7] - 0.5 * sets[7], "5 ms": None},
                          {"2.5 ms": z[8] - 2 * sets[8]}]
    folder = _folder(tmp_path, "rises", 1536000.0, z, deep, [0.3] * 9, after_stop=after)
    row = convergence.study_table([folder]).iloc[0]
    assert (row["force_blows"], row["energy_blows"], row["unread_blows"]) == (0, 1, 2)
    assert row["median_rise_after_stop_m"] == pytest.approx(
        np.median([2 * sets[6], 0.5 * sets[7], 2 * sets[8]]), rel=1e-9)
    energy = 0.5 * (M_I + M_H) * V_I**2 + (M_I + M_H) * 9.81 * sets[7]
    expected = energy / (RHO * 9.81 * D * (z[7] ** 3 - z[6] ** 3) / 3)
    assert row["median_k_z_energy"] == pytest.approx(expected, rel=1e-12)


def test_a_blow_that_moved_by_nothing_is_read_neither_by_force_nor_by_energy(tmp_path):
    """A late blow that set, rebounded and rose by less than the resolution (a refusal)
    did not bounce: the force at its deepest point is the weight at rest; nor did it
    spend its energy along a set. No reading, and no ratio in the median."""
    z, deep = _series(0.010, n=9, rebound=1e-5)
    z[7] = z[6] + 2e-7  # blow 8 sets 0.2 um, rebounds 0.1 um, rises by nothing
    deep[7] = z[7] + 1e-7
    weight = (M_I + M_H) * 9.81
    after = [{"2.5 ms": depth, "5 ms": depth} for depth in z]
    folder = _folder(tmp_path, "refusal", 1536000.0, z, deep, [weight] * 9, after_stop=after)
    row = convergence.study_table([folder]).iloc[0]
    assert (row["force_blows"], row["energy_blows"], row["unread_blows"]) == (0, 2, 1)
    sets = np.diff(np.r_[0.024, z])
    assert row["median_rebound_over_set"] == pytest.approx(
        np.median([1e-5 / sets[6], 1e-5 / sets[8]]), rel=1e-9)


def test_verdict_applies_the_five_percent_rule_against_the_control(tmp_path):
    folders = []
    for name, k, gain in (("k1", 12000.0, 0.0100), ("k1b", 12000.0, 0.0102),
                          ("k4", 48000.0, 0.0110), ("k16", 192000.0, 0.0113)):
        z, deep = _series(gain)
        folders.append(_folder(tmp_path, name, k, z, deep, [0.5] * 6, resettled=name != "k1"))
    table = convergence.study_table(folders)
    result = convergence.verdict(table, control=("k1", "k1b"))
    assert result["stiffnesses"] == [12000.0, 48000.0, 192000.0]
    assert result["gains_m"][0] == pytest.approx(0.0100)  # the control left out of the mean
    assert result["control_difference_m"] == pytest.approx(0.0002, rel=1e-9)
    assert result["stiffest_pair_difference"] == pytest.approx(0.0003 / 0.01115, rel=1e-9)
    assert result["converged"] and result["above_control"]
    # 7 % apart: not converged
    z, deep = _series(0.0120)
    folders[-1] = _folder(tmp_path, "k16_far", 192000.0, z, deep, [0.5] * 6)
    assert not convergence.verdict(convergence.study_table(folders), ("k1", "k1b"))["converged"]


def test_rigid_limit_extrapolation_recovers_an_exact_inverse_square_root_law(tmp_path):
    g_inf, a = 0.0120, -0.20  # gain = g_inf + a k^-1/2
    folders = []
    for k in (3000.0, 12000.0, 48000.0, 192000.0):
        z, deep = _series(g_inf + a / math.sqrt(k))
        folders.append(_folder(tmp_path, f"k{k:.0f}", k, z, deep, [0.5] * 6))
    result = convergence.verdict(convergence.study_table(folders))
    assert result["gain_rigid_m"] == pytest.approx(g_inf, abs=1e-12)
    assert result["slope"] == pytest.approx(a, rel=1e-9)
    assert result["gain_rigid_sd_m"] < 1e-12
    assert result["extrapolation_valid"]
    assert "Extrapolated: a straight line in k^-1/2 gives 12.00 +- 0.00 mm" in (
        convergence.verdict_markdown(result))
    # a control spread of 0.2 mm is the floor of the uncertainty
    z, deep = _series(g_inf + a / math.sqrt(12000.0) + 2e-4)
    folders.append(_folder(tmp_path, "k12000b", 12000.0, z, deep, [0.5] * 6))
    noisy = convergence.verdict(convergence.study_table(folders), ("k12000", "k12000b"))
    assert noisy["gain_rigid_m"] == pytest.approx(g_inf, abs=1e-12)
    assert noisy["gain_rigid_sd_m"] > 1e-4


def test_a_gain_that_still_bends_in_k_to_the_minus_half_is_not_extrapolated(tmp_path):
    """The study's own numbers (2026-12-22): 10.70, 11.61 and 13.90 mm at 12000, 48000
    and 192000 N/m. The slopes between neighbours in k^-1/2 differ by a factor 5: the
    straight line's rigid limit is reported but not trusted, and the page says why."""
    folders = []
    for k, gain in ((12000.0, 0.01070), (48000.0, 0.01161), (192000.0, 0.01390)):
        z, deep = _series(gain)
        folders.append(_folder(tmp_path, f"k{k:.0f}", k, z, deep, [0.5] * 6))
    result = convergence.verdict(convergence.study_table(folders))
    slopes = result["neighbour_slopes"]
    assert slopes[1] / slopes[0] == pytest.approx(5.03, rel=0.01)
    assert not result["extrapolation_valid"] and not result["converged"]
    page = convergence.verdict_markdown(result)
    assert "No rigid limit can be read yet" in page and "**not converged**" in page


def test_a_series_short_of_the_common_blows_is_left_out_and_named(tmp_path):
    """Asked for 6 common blows, a series that has run 4 is left out of the verdict
    and named, instead of making it NaN. Being the stiffest, it leaves no verdict: the
    two that agree are not the study's stiffest pair (until 2026-12-24 they were called
    converged, while 768000 N/m, 13 % deeper, was short of 30 blows)."""
    folders = []
    for name, k, gain, n in (("k1", 12000.0, 0.0100, 6), ("k4", 48000.0, 0.0102, 6),
                             ("k16", 192000.0, 0.0150, 4)):
        z, deep = _series(gain, n=n)
        folders.append(_folder(tmp_path, name, k, z, deep, [0.5] * n))
    result = convergence.verdict(convergence.study_table(folders, blows=6))
    assert result["stiffnesses"] == [12000.0, 48000.0]
    assert result["short_of_common_blows"] == ["k16 (4 blows)"]
    assert result["stiffest_pair_difference"] == pytest.approx(0.0002 / 0.0101, rel=1e-9)
    assert result["stiffer_short"] == ["k16"] and not result["converged"]
    text = convergence.verdict_markdown(result)
    assert "Left out, short of those blows: k16 (4 blows)." in text
    assert "**no verdict yet**" in text and "**converged**" not in text
    # the same pair with the short series the softest: it decides
    softer = _folder(tmp_path, "k0", 3000.0, *_series(0.0090, n=4), [0.5] * 4)
    result = convergence.verdict(convergence.study_table(folders[:2] + [softer], blows=6))
    assert result["stiffer_short"] == [] and result["converged"]
    assert "**converged**" in convergence.verdict_markdown(result)
    # a control that alone differs by more than the rule leaves too few blows to judge
    twins = [_folder(tmp_path, n, 48000.0, *_series(g, n=6), [0.5] * 6, resettled=r)
             for n, g, r in (("t1", 0.0100, False), ("t2", 0.0110, True))]
    result = convergence.verdict(convergence.study_table(folders[:1] + twins, blows=6),
                                 control=("t1", "t2"))
    assert result["stiffest_pair_difference"] <= 0.05  # the pair agrees; the control does not
    assert not result["resolvable"] and not result["converged"]
    assert "**too few blows to judge**" in convergence.verdict_markdown(result)


def test_early_stop_table_reads_the_error_of_a_blow_ended_at_each_lag(tmp_path):
    """Blows 1-2 run before the record existed (None); blows 3-4 record the depth 5 and
    10 ms after the first stop, 30 and 10 um short of the rest depth at 5 ms, 0 and 2 um
    at 10 ms; a lag past the rule's end (None) is left out."""
    z, deepest = _series(0.01, n=4)
    folder = _folder(tmp_path, "a", 12000.0, z, deepest, [5.0] * 4)
    path = folder / "state" / "s" / "state.json"
    state = json.loads(path.read_text())
    state["depth_after_stop_m"] = [None, None,
                                   {"5 ms": z[2] - 3e-5, "10 ms": z[2], "40 ms": None},
                                   {"5 ms": z[3] + 1e-5, "10 ms": z[3] - 2e-6, "40 ms": None}]
    path.write_text(json.dumps(state))
    table = early_stop.early_stop_table([folder]).set_index("lag_s")
    assert list(table.index) == pytest.approx([5e-3, 1e-2])
    assert table["blows"].tolist() == [2, 2] and table["first_blow"].tolist() == [3, 3]
    assert table["max_error_m"].to_numpy() == pytest.approx([3e-5, 2e-6])
    assert table["median_error_m"].to_numpy() == pytest.approx([2e-5, 1e-6])
    assert table["within_tolerance"].tolist() == [1, 2]
    assert table["simulated_s_lag"].to_numpy() == pytest.approx([0.009, 0.014])
    assert "| `a` | 5 | 2 (3) | 30.0 | 20.0 | 1 of 2 | 9.0 / 50.0 |" in \
        early_stop.early_stop_markdown(table.reset_index())


def test_a_protocol_check_compares_two_folders_against_the_rule_and_the_control(tmp_path):
    """The damping (or time-step) check: two folders at one stiffness, their gains'
    relative difference against 5 % and the control's over the same blows; None while
    one is short of the common blows or the control does not resolve the rule."""
    folders = []
    for name, k, gain in (("k1", 12000.0, 0.0100), ("k1b", 12000.0, 0.0101),
                          ("k8", 96000.0, 0.0150), ("k8_tau10", 96000.0, 0.0160)):
        z, deep = _series(gain, n=12)
        folders.append(_folder(tmp_path, name, k, z, deep, [0.5] * 12))
    table = convergence.study_table(folders)
    check = convergence.pair_check(table, ("k8", "k8_tau10"), ("k1", "k1b"))
    assert check["relative_difference"] == pytest.approx(0.0010 / 0.0155, rel=1e-9)
    assert check["control_relative_difference"] == pytest.approx(0.0001 / 0.01005, rel=1e-9)
    assert check["passes"] is False  # 6.5 % > 5 %
    assert "6.5 % apart" in convergence.pair_check_markdown("damping", check)
    z, deep = _series(0.0153, n=12)
    folders[-1] = _folder(tmp_path, "k8_tau10b", 96000.0, z, deep, [0.5] * 12)
    table = convergence.study_table(folders)
    assert convergence.pair_check(table, ("k8", "k8_tau10b"), ("k1", "k1b"))["passes"] is True
    # a control 10 % apart cannot resolve a 5 % rule
    z, deep = _series(0.0111, n=12)
    folders[1] = _folder(tmp_path, "k1c", 12000.0, z, deep, [0.5] * 12)
    table = convergence.study_table(folders)
    assert convergence.pair_check(table, ("k8", "k8_tau10b"), ("k1", "k1c"))["passes"] is None
    # over fewer than CHECK_MIN_BLOWS blows no check is read (a pair 1 % apart)
    early = convergence.study_table(folders, blows=convergence.CHECK_MIN_BLOWS - 1)
    assert convergence.pair_check(early, ("k8", "k8_tau10b"))["passes"] is None
    # short of the common blows
    z, deep = _series(0.0153, n=3)
    folders[-1] = _folder(tmp_path, "k8_short", 96000.0, z, deep, [0.5] * 3)
    table = convergence.study_table(folders, blows=6)
    assert convergence.pair_check(table, ("k8", "k8_short"))["passes"] is None


def test_a_hertz_folder_is_in_the_table_but_not_on_the_stiffness_ladder(tmp_path):
    """Hertz contacts have no one stiffness: the row names the modulus, the verdict's
    stiffest pair stays the Hooke folders', and a comparison reads no rule."""
    folders = []
    for name, k, gain in (("k1", 12000.0, 0.0100), ("k4", 48000.0, 0.0110),
                          ("k16", 192000.0, 0.0113)):
        z, deep = _series(gain, n=12)
        folders.append(_folder(tmp_path, name, k, z, deep, [0.5] * 12))
    z, deep = _series(0.0150, n=12)
    folders.append(_folder(tmp_path, "hertz", 12000.0, z, deep, [0.5] * 12, modulus=63e9))
    table = convergence.study_table(folders)
    row = table.set_index("folder").loc["hertz"]
    assert row["contact_law"] == "hertz" and math.isnan(row["normal_stiffness_n_m"])
    assert row["young_modulus_pa"] == 63e9
    assert "| `hertz` | Hertz, E = 63 GPa | 12 |" in convergence.study_markdown(table)
    result = convergence.verdict(table)
    assert result["stiffnesses"] == [12000.0, 48000.0, 192000.0]
    assert result["stiffest_pair_difference"] == pytest.approx(0.0003 / 0.01115, rel=1e-9)
    compared = convergence.pair_check(table, ("k16", "hertz"))
    assert compared["relative_difference"] == pytest.approx(0.0037 / 0.01315, rel=1e-9)
    text = convergence.pair_check_markdown("Hertz", compared, judged=False)
    assert "28.1 % apart." in text and "rule" not in text and "passes" not in text


def test_a_hertz_modulus_ladder_is_judged_by_its_own_rule_and_read_in_e_to_the_minus_two_fifths(
        tmp_path):
    """Hertz folders at three moduli are their own ladder (the Hooke folders left out):
    the stiffest pair by modulus, and an exact g_inf + a E^-2/5 law recovered."""
    g_inf, a = 0.0150, -40.0  # gain = g_inf + a E^-2/5 (E in Pa): 3.4 mm less at 3.9 GPa
    folders = []
    for name, k, gain in (("k1", 12000.0, 0.0100), ("k4", 48000.0, 0.0110)):
        z, deep = _series(gain, n=12)
        folders.append(_folder(tmp_path, name, k, z, deep, [0.5] * 12))
    for modulus in (3.9375e9, 15.75e9, 63e9):
        z, deep = _series(g_inf + a * modulus**-0.4, n=12)
        folders.append(_folder(tmp_path, f"ve{modulus:.0e}", 12000.0, z, deep, [0.5] * 12,
                               modulus=modulus, law="hertz_viscoelastic"))
    table = convergence.study_table(folders)
    hooke = convergence.verdict(table)
    assert hooke["stiffnesses"] == [12000.0, 48000.0] and "gain_rigid_m" not in hooke
    ladder = convergence.verdict(table, law="hertz_viscoelastic")
    assert ladder["stiffnesses"] == [3.9375e9, 15.75e9, 63e9]
    assert ladder["stiffest_pair"] == [15.75e9, 63e9]
    g16, g63 = (g_inf + a * e**-0.4 for e in (15.75e9, 63e9))
    assert ladder["stiffest_pair_difference"] == pytest.approx(
        abs(g63 - g16) / (0.5 * (g16 + g63)), rel=1e-9)
    assert ladder["gain_rigid_m"] == pytest.approx(g_inf, abs=1e-12)
    assert ladder["slope"] == pytest.approx(a, rel=1e-9)
    assert ladder["extrapolation_valid"]
    page = convergence.verdict_markdown(ladder)
    assert "at 3.9375 GPa" in page and "(15.75 GPa and 63 GPa)" in page
    assert "a straight line in E^-2/5 gives 15.00 +- 0.00 mm" in page and "Pa^2/5" in page


def test_the_study_script_judges_each_ladder_over_its_stiffest_pairs_blows(tmp_path, monkeypatch):
    """``scripts/dem_study.py`` on a study of two Hooke folders (12 blows) and three
    viscoelastic Hertz ones (3, 8 and 6 blows, softest first): the Hooke verdict over 12
    blows, the Hertz ladder's over the 6 that its two stiffest share (the softest, still
    short of them, left out and named), both on the page, and the figure written."""
    import runpy
    import sys
    from pathlib import Path

    for name, k, gain in (("tube40_k1", 12000.0, 0.0100), ("tube40_k4", 48000.0, 0.0110)):
        z, deep = _series(gain, n=12)
        _folder(tmp_path, name, k, z, deep, [0.5] * 12)
    for name, modulus, gain, n in (("tube40_ve04", 3.9375e9, 0.0085, 3),
                                   ("tube40_ve16", 15.75e9, 0.0090, 8),
                                   ("tube40_ve63", 63e9, 0.0093, 6)):
        z, deep = _series(gain, n=n)
        _folder(tmp_path, name, 12000.0, z, deep, [0.5] * n, modulus=modulus,
                law="hertz_viscoelastic")
    script = Path(__file__).resolve().parents[1] / "scripts" / "dem_study.py"
    monkeypatch.setattr(sys, "argv", [str(script), str(tmp_path)])
    runpy.run_path(str(script), run_name="__main__")
    result = json.loads((tmp_path / "study.json").read_text())
    assert result["common_blows"] == 12 and result["stiffnesses"] == [12000.0, 48000.0]
    ladder = result["ladders"]["hertz_viscoelastic"]
    assert ladder["common_blows"] == 6 and ladder["stiffnesses"] == [15.75e9, 63e9]
    assert ladder["short_of_common_blows"] == ["tube40_ve04 (3 blows)"]
    g16 = _series(0.0090, n=8)[0][5] - 0.024  # blow 6 of the 8-blow series
    assert ladder["gains_m"] == pytest.approx([g16, 0.0093], rel=1e-9)
    page = (tmp_path / "study.md").read_text()
    assert "**Viscoelastic Hertz contacts, by Young's modulus**" in page
    assert "(15.75 GPa and 63 GPa)" in page
    assert "Left out, short of those blows: tube40_ve04 (3 blows)." in page
    assert (tmp_path / "study.png").stat().st_size > 10_000
