"""The controller sub-diagram: any of its blocks can be swapped for a user's own Drake system.

The contract (``slopebal_drake.controller.REPLACEABLE`` and ``SIGNALS``): a replacement has the
output ports the rest of the loop reads from that block, and its inputs are connected by name.
The check here is behavioural: a user's estimator that copies ``alpha_foot`` (eq. (20) with the
gate always open, written as a stateless system) must reproduce the built-in ``always_update``
mode's closed loop exactly, since that mode sets ``alpha_est(i) = alpha_foot(i)`` in the same
update that computes ``alpha_foot(i)``.
"""

import json

import numpy as np
import pytest
from user_blocks import GateOpenEstimator, ReadsAnUnknownSignal

from slopebal_drake.controller import (
    BASELINE_MODES,
    REPLACEABLE,
    SIGNALS,
    ControllerParams,
    ReplacementError,
    build_controller,
)
from slopebal_drake.diagram import CONTROLLER_CHANNELS, build_diagram
from slopebal_drake.experiments import run_scenario
from slopebal_drake.faults import FAULT_CHANNELS
from slopebal_drake.robot.model import JOINT_NAMES
from slopebal_drake.run import simulate
from slopebal_drake.scenario import load_scenario

DURATION_S = 2.2  # the board starts moving at 1 s: 1.2 s of changing slope


def _scenario():
    s = load_scenario("experiment_II")
    s.duration_s = DURATION_S
    return s


@pytest.fixture(scope="module")
def replaced_and_builtin():
    s = _scenario()
    replaced = build_diagram(s, replace={"estimator": GateOpenEstimator})
    builtin = build_diagram(s, estimator_mode="always_update")
    return (replaced, simulate(replaced, DURATION_S, progress=False),
            simulate(builtin, DURATION_S, progress=False))


def test_replaced_estimator_sits_in_the_loop_by_name(replaced_and_builtin):
    """The replacement is the block named ``estimator``; the logic estimator stays beside it as
    ``foot_estimator`` and feeds its ``alpha_foot_in``."""
    loop, _, _ = replaced_and_builtin
    assert isinstance(loop.controller.estimator, GateOpenEstimator)
    assert loop.controller.estimator.get_name() == "estimator"
    assert loop.controller.foot_estimator.get_name() == "foot_estimator"


def test_replaced_estimator_reproduces_the_builtin_mode_exactly(replaced_and_builtin):
    """Same estimate, same COM reference, same COP, sample for sample, while the board moves."""
    _, replaced, builtin = replaced_and_builtin
    assert not replaced.fell and not builtin.fell
    assert np.ptp(builtin.logs["alpha_est"][1]) > np.radians(1.0)  # the slope did change
    for channel in ("alpha_est", "alpha_filter", "theta_d", "p_BCom_d", "p_cop"):
        np.testing.assert_array_equal(replaced.logs[channel], builtin.logs[channel], channel)


def test_a_replacement_without_fault_ports_is_not_logged_for_faults(replaced_and_builtin):
    _, replaced, builtin = replaced_and_builtin
    assert "estimator_fault_count" not in replaced.logs
    assert "estimator_fault_count" in builtin.logs


def _build(replace, params=None):
    return build_controller(params or ControllerParams(), list(JOINT_NAMES), replace=replace)


def test_unknown_block_name_is_a_named_error():
    with pytest.raises(ValueError, match="'planner' is not a replaceable controller block "
                                         r"\(allowed: resultant, estimator,"):
        _build({"planner": GateOpenEstimator})


def test_missing_output_port_is_a_named_error():
    with pytest.raises(ValueError, match=r"replace\['filter'\]: the system has no output port "
                                         "'alpha_filter'"):
        _build({"filter": GateOpenEstimator})


def test_wrong_output_size_is_a_named_error():
    with pytest.raises(ValueError, match=r"replace\['estimator'\]: output port 'alpha_est' "
                                         r"must have size 2 \(got 1\)"):
        _build({"estimator": lambda: GateOpenEstimator(alpha_est_size=1)})


def test_input_that_is_not_a_controller_signal_is_a_named_error():
    with pytest.raises(ValueError, match="controller block 'estimator': input port "
                                         "'board_angle' is not a controller signal"):
        _build({"estimator": ReadsAnUnknownSignal})


def test_not_a_system_is_a_named_error():
    with pytest.raises(ReplacementError, match=r"replace\['estimator'\] must be a Drake System"):
        _build({"estimator": lambda: "an estimator"})


def test_a_baseline_and_a_replaced_estimator_together_are_refused():
    params = ControllerParams(baseline=BASELINE_MODES["imu_pi"]())
    with pytest.raises(ValueError, match="cannot both be given"):
        _build({"estimator": GateOpenEstimator}, params)


def test_every_replaceable_block_has_the_ports_the_contract_names():
    """The built-in blocks satisfy :data:`REPLACEABLE` themselves (sizes included)."""
    c = _build({})
    for name, ports in REPLACEABLE.items():
        block = getattr(c, name)
        for port, size in ports.items():
            size = 2 * len(JOINT_NAMES) if size is None else size
            assert block.GetOutputPort(port).size() == size, (name, port)


def test_run_scenario_names_the_replaced_blocks(tmp_path):
    """A run with a swapped block says so in ``metrics.json``, so its numbers cannot pass for
    the paper's controller's."""
    s = _scenario()
    s.duration_s = 0.3
    data = run_scenario(s, tmp_path, progress=False, plots=False,
                        replace={"estimator": GateOpenEstimator})
    assert data["replaced_blocks"] == {"estimator": "GateOpenEstimator"}
    assert json.loads((tmp_path / "metrics.json").read_text())["replaced_blocks"] == {
        "estimator": "GateOpenEstimator"}


def test_the_contract_names_every_port_the_loop_reads():
    """REPLACEABLE lists, per block, every output that another block (SIGNALS) or the closed
    loop's loggers (CONTROLLER_CHANNELS, fault counts aside) read, and the desired state."""
    read = {(block, port) for block, port in filter(None, SIGNALS.values())}
    read |= {tuple(name.split(".")) for channel, name in CONTROLLER_CHANNELS.items()
             if channel not in FAULT_CHANNELS}
    read.add(("ik", "desired_state"))
    for block, port in read:
        if block in REPLACEABLE:
            assert port in REPLACEABLE[block], (block, port)
        else:
            assert block == "foot_estimator", block  # the logic estimator, never replaced
