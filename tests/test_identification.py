"""K_s identification: re-identified on the simulated robot, against the stored defaults.

The admittance's per-variant defaults (``AdmittanceParams.for_variant``) are the values this
identification produced; re-running it must give them back within 10 %.  One identification per
variant (both axes, 9 settled pushes) takes about 6-10 s on the 2-core machine.  Notebook 01 (the
blocks' responses and the identification plot) is executed by tests/test_notebooks.py.
"""

import functools

import numpy as np
import pytest

from slopebal_drake.identification import identify_K_s, summary
from slopebal_drake.robot import model as m
from slopebal_drake.systems import AdmittanceParams


@functools.cache
def _identify(variant: str):
    result = identify_K_s(variant)
    print("\n" + summary(result))
    return result


@pytest.fixture(scope="module", params=m.VARIANTS)
def identified(request):
    return _identify(request.param)


def test_the_springs_make_the_robot_softer_on_both_axes():
    """The series-elastic robot is the rigid one with springs in series at its joints: its
    COM-level stiffness, identified afresh on each, is lower on both axes (a physical bound the
    stored defaults do not enter)."""
    soft, rigid = _identify("series_elastic").K_s, _identify("rigid").K_s
    assert np.all(np.asarray(soft) < np.asarray(rigid)), (soft, rigid)


def test_reidentified_K_s_matches_stored_defaults_within_10_percent(identified):
    stored = AdmittanceParams.for_variant(identified.variant).K_s
    np.testing.assert_allclose(identified.K_s, stored, rtol=0.10)


def test_static_model_fits_the_pushes(identified):
    for fit in identified.fits.values():
        torque_scale = np.max(np.abs(fit.tau_ext))
        assert fit.residual_max < 0.01 * torque_scale
        assert np.all(fit.drift < 1e-3)  # [rad/s], settled


def test_pushes_deflect_the_com_in_the_torque_direction(identified):
    for fit in identified.fits.values():
        assert np.all(np.sign(np.diff(fit.tau_ext[1:])) > 0)  # forces are sorted ascending
        order = np.argsort(fit.tau_ext)
        assert np.all(np.diff(fit.q[order]) > 0)


def test_scaled_springs_add_their_compliance_in_series_with_the_rest():
    """Sagittal K_s with every spring 4x the data sheet's: the springs' share of the COM-level
    compliance, 1/K_s(1x) - 1/K_s(rigid) (both identified afresh here), is divided by 4 and the
    rest kept, 1/K_s(4x) = 1/K_s(rigid) + (1/K_s(1x) - 1/K_s(rigid)) / 4, within 10 %."""
    from slopebal_drake.identification import KsIdentificationConfig

    scale = 4.0
    config = KsIdentificationConfig(spring_scale=m.SpringScale(scale, scale, scale))
    measured = identify_K_s("series_elastic", config).K_s[1]
    k1 = _identify("series_elastic").K_s[1]
    k_rigid = _identify("rigid").K_s[1]
    expected = 1.0 / (1.0 / k_rigid + (1.0 / k1 - 1.0 / k_rigid) / scale)
    assert measured == pytest.approx(expected, rel=0.10)
