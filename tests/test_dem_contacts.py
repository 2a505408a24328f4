"""The DEM's contact laws against closed forms: two grains meeting head-on, alone, with
the engine's own commands (:func:`granular_hammer.dem.checks.collide_pair`)."""

import json
import math

import pytest

from granular_hammer.dem.spec import HERTZ_KEYS, Material, SpecError, load_campaign
from granular_hammer.dem.store import material_settings

pytest.importorskip("lammps", reason="the DEM extra (pip install 'granular-hammer[dem]')")

from granular_hammer.dem.checks import collide_pair  # noqa: E402


@pytest.mark.parametrize("law", ["hertz", "hertz_viscoelastic"])
@pytest.mark.parametrize("speed", [0.1, 1.0])
def test_a_nearly_elastic_hertz_collision_lasts_as_johnson_says(speed, law):
    """Glass (E 63 GPa, nu 0.23), restitution 0.99: the contact lasts 2.87 (m*^2 /
    (R* E*^2 v))^(1/5) (Johnson, Contact Mechanics, 11.24), within one time step
    (the duration is counted in whole steps), and the grains part at 0.99 v (2 %),
    under either implementation of Hertz's law."""
    material = Material(contact_law=law, restitution=0.99, time_step_fraction=1 / 24)
    d = material.grain_diameter_min_m
    mass = material.grain_density_kg_m3 * math.pi / 6 * d**3
    e_star = 63e9 / (2 * (1 - 0.23**2))
    johnson = 2.87 * ((mass / 2) ** 2 / (d / 4 * e_star**2 * speed)) ** 0.2
    result = collide_pair(material, speed)
    assert abs(result["duration_s"] - johnson) <= result["time_step_s"]
    assert result["restitution"] == pytest.approx(0.99, abs=0.02)


def test_hertz_restitution_is_the_same_at_every_speed():
    """``damping coeff_restitution``: e = 0.5 at 0.1, 0.3 and 1 m/s (within 0.03, the
    time discretisation at 24 steps a contact)."""
    material = Material(contact_law="hertz", restitution=0.5, time_step_fraction=1 / 24)
    for speed in (0.1, 0.3, 1.0):
        assert collide_pair(material, speed)["restitution"] == pytest.approx(0.5, abs=0.03)


def test_the_viscoelastic_restitution_solves_its_equation_as_scipy_does():
    """``x'' = -x^(3/2) - beta sqrt(x) x'`` from (0, 1): the package's fixed-step
    integration against SciPy's adaptive one at tight tolerance (1e-5); no damping
    parts the grains at their approaching speed; the damping found for a restitution
    gives it back."""
    from scipy.integrate import solve_ivp

    from granular_hammer.dem.spec import viscoelastic_damping, viscoelastic_restitution

    def parted(t, y):
        return y[0]

    parted.terminal, parted.direction = True, -1
    for beta in (0.2, 0.6, 1.5):
        solved = solve_ivp(lambda t, y, b=beta: [y[1], -math.sqrt(max(y[0], 0.0))
                                                 * (y[0] + b * y[1])],
                           (1e-9, 50.0), [1e-9, 1.0], events=parted, rtol=1e-12, atol=1e-14)
        assert viscoelastic_restitution(beta) == pytest.approx(-solved.y_events[0][0][1],
                                                               abs=1e-5)
    assert viscoelastic_restitution(0.0) == pytest.approx(1.0, abs=1e-8)
    assert viscoelastic_restitution(viscoelastic_damping(0.5)) == pytest.approx(0.5, abs=1e-8)


def test_viscoelastic_hertz_restitution_falls_with_speed_as_its_law_says():
    """``hertz_viscoelastic`` (LAMMPS gran/hertz/history), e = 0.5 asked of two mean
    grains at 1 m/s: LAMMPS's collisions part with the restitution of the
    dimensionless equation at ``beta (v / 1 m/s)^(1/5)`` at 0.1, 0.3 and 1 m/s (within
    0.01, the time discretisation at 24 steps a contact): 0.5 at the reference speed,
    about 0.64 at a tenth of it."""
    from granular_hammer.dem.spec import viscoelastic_damping, viscoelastic_restitution

    material = Material(contact_law="hertz_viscoelastic", restitution=0.5,
                        time_step_fraction=1 / 24)
    beta = viscoelastic_damping(0.5)
    found = {}
    for speed in (0.1, 0.3, 1.0):
        found[speed] = collide_pair(material, speed, diameter=material.grain_diameter_m)
        assert found[speed]["restitution"] == pytest.approx(
            viscoelastic_restitution(beta * speed**0.2), abs=0.01)
    assert found[1.0]["restitution"] == pytest.approx(0.5, abs=0.01)
    assert found[0.1]["restitution"] - found[1.0]["restitution"] > 0.1


def test_a_hooke_collision_of_mean_grains_is_the_damped_oscillator():
    """Hooke with gamma_n chosen for the mean pair: half a period of the damped
    oscillator, pi / (omega sqrt(1 - zeta^2)), and the restitution asked for, at a
    step fine enough that the discretisation is below the tolerance (60 a contact)."""
    material = Material(normal_stiffness_n_m=768000.0, restitution=0.5,
                        time_step_fraction=1 / 60)
    d = material.grain_diameter_m
    m_eff = material.grain_density_kg_m3 * math.pi / 6 * d**3 / 2
    zeta = -math.log(0.5) / math.sqrt(math.pi**2 + math.log(0.5) ** 2)
    half_period = math.pi / (math.sqrt(768000.0 / m_eff) * math.sqrt(1 - zeta**2))
    for speed in (0.1, 1.0):
        result = collide_pair(material, speed, diameter=d)
        assert abs(result["duration_s"] - half_period) <= 1.5 * result["time_step_s"]
        assert result["restitution"] == pytest.approx(0.5, abs=0.02)


def test_hertz_keys_are_read_checked_and_recorded_only_for_hertz(tmp_path):
    """A Hooke material's recorded settings are those of every state written before
    Hertz contacts existed (no Hertz key: the running series resume); a Hertz one
    records its law and modulus; a wrong law or Poisson ratio is refused naming the
    entry; the provenance names the law."""
    from test_dem import SPEC  # the smoke test's bed and series, this material

    path = tmp_path / "spec.toml"

    def write(material: str) -> None:
        path.write_text(SPEC.replace("normal_stiffness_n_m = 3000.0", material))

    write("normal_stiffness_n_m = 3000.0")
    hooke = load_campaign(path)
    assert not set(HERTZ_KEYS) & set(material_settings(hooke))
    write('contact_law = "hertz"\nyoung_modulus_pa = 7e10')
    hertz = load_campaign(path)
    recorded = material_settings(hertz)
    assert recorded["contact_law"] == "hertz" and recorded["young_modulus_pa"] == 7e10
    assert json.loads(json.dumps(recorded)) == recorded
    for bad, words in (('contact_law = "hertzian"', "contact_law"),
                       ('contact_law = "hertz"\npoisson_ratio = 0.6', "poisson_ratio"),
                       ('contact_law = "hertz"\nyoung_modulus_pa = -1.0', "young_modulus_pa")):
        write(bad)
        with pytest.raises(SpecError, match=words) as err:
            load_campaign(path)
        assert str(path) in str(err.value) and "[material]" in str(err.value)
    from granular_hammer.dem.records import contact_description

    assert "Hertz" in contact_description(hertz.material)
    assert "gran/hooke/history" in contact_description(hooke.material)
    write('contact_law = "hertz_viscoelastic"')
    viscoelastic = load_campaign(path)
    assert material_settings(viscoelastic)["contact_law"] == "hertz_viscoelastic"
    assert "gran/hertz/history" in contact_description(viscoelastic.material)
    write('contact_law = "hertz_viscoelastic"\nrestitution = 1.0')
    with pytest.raises(SpecError, match="restitution"):
        load_campaign(path)
