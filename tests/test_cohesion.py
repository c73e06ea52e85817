import math

import pytest

from strawcal.cohesion import (
    effective_modulus,
    peak_sjkr_tensile_force,
    pulloff_force,
    sjkr_energy_density,
)


def test_pulloff_matching_reproduces_the_jkr_force(config):
    e = effective_modulus(config.straw, config.straw)
    for gamma in (0.01, 0.03, 0.11):
        for r_star in (1e-3, 2e-3):
            k = sjkr_energy_density(gamma, e, r_star)
            assert peak_sjkr_tensile_force(k, e, r_star) == pytest.approx(pulloff_force(gamma, r_star))


def test_values_from_the_notes(config):
    # LIGGGHTS_NOTES: 16,700 / 24,100 / 30,300 / 37,100 J/m3 for r = 2 mm straw pairs
    e = effective_modulus(config.straw, config.straw)
    got = [sjkr_energy_density(g, e, 1e-3) for g in (0.01, 0.03, 0.06, 0.11)]
    assert [round(v, -2) for v in got] == [16700, 24100, 30300, 37100]


def test_peak_is_a_maximum_of_the_net_force():
    e, r, k = 1.4e6, 1e-3, 20000.0
    net = [2 * math.pi * k * r * d - 4 / 3 * e * math.sqrt(r) * d**1.5
           for d in [i * 1e-7 for i in range(1, 20000)]]
    assert max(net) == pytest.approx(peak_sjkr_tensile_force(k, e, r), rel=1e-3)
    assert sjkr_energy_density(0.0, e, r) == 0.0
