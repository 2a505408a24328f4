"""The DEM's contact laws against closed forms: two grains meeting head-on, alone, with
the engine's own commands (:func:`granular_hammer.dem.checks.collide_pair`)."""

import json
import math

import pytest

from granular_hammer.dem.spec import HERTZ_KEYS, Material, SpecError, load_campaign
from granular_hammer.dem.store import material_settings

pytest.importorskip("lammps", reason="the DEM extra (pip install 'granular-hammer[dem]')")

from granular_hammer.dem.checks import collide_pair  # noqa: E402


@pytest.mark.parametrize("speed", [0.1, 1.0])
def test_a_nearly_elastic_hertz_collision_lasts_as_johnson_says(speed):
    """Glass (E 63 GPa, nu 0.23), restitution 0.99: the contact lasts 2.87 (m*^2 /
    (R* E*^2 v))^(1/5) (Johnson, Contact Mechanics, 11.24), within one time step
    (the duration is counted in whole steps), and the grains part at 0.99 v (2 %)."""
    material = Material(contact_law="hertz", restitution=0.99, time_step_fraction=1 / 24)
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
