"""K_s identification: re-identified on the simulated robot, against the stored defaults.

The admittance's per-variant defaults (``AdmittanceParams.for_variant``) are the values this
identification produced; re-running it must give them back within 10 %.  One identification per
variant (both axes, 9 settled pushes) takes about 6-10 s on the 2-core machine.  Notebook 01 (the
blocks' responses and the identification plot) is executed by tests/test_notebooks.py.
"""

import numpy as np
import pytest

from slopebal_drake.identification import identify_K_s, summary
from slopebal_drake.robot import model as m
from slopebal_drake.systems import AdmittanceParams


@pytest.fixture(scope="module", params=m.VARIANTS)
def identified(request):
    result = identify_K_s(request.param)
    print("\n" + summary(result))
    return result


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
