"""``slopebal_drake.diagram``: the controller's parameters from a scenario, and the warning a
scenario gets when its admittance is eq. (12) at gains whose discrete law is unstable.

Expected values from the reduced model's formula, written here: ``I = m l^2 + 1 kg m^2``, the
virtual damping ratio ``B_d / (2 sqrt(K_d I))``, and the fast mode's growth rate
``(B_d^2 - K_d I) / (2 I B_d)`` (``docs/stability.md``), positive above damping ratio 1/2.
"""

import math
import warnings

import numpy as np
import pytest

from slopebal_drake.diagram import AdmittanceStabilityWarning, controller_params_from_scenario
from slopebal_drake.scenario import load_scenario

MASS = 31.46  # [kg]
L = 0.53  # [m]
COM_B = np.array([0.0, 0.0, L])  # the nominal COM straight above B's origin
I = MASS * L**2 + 1.0  # [kg m^2]


def _zeta(K_d, B_d):
    return B_d / (2.0 * math.sqrt(K_d * I))


def _growth(K_d, B_d):
    return (B_d**2 - K_d * I) / (2.0 * I * B_d)


def test_eq12_at_the_papers_gains_warns_once_per_axis():
    """experiment_II_paper_gains (eq. (12), damping ratios 1.44 / 0.76): one warning per axis,
    naming the gains, the damping ratio and the fast mode's growth rate."""
    s = load_scenario("experiment_II_paper_gains")
    with pytest.warns(AdmittanceStabilityWarning) as record:
        controller_params_from_scenario(s, COM_B, MASS)
    messages = [str(w.message) for w in record]
    assert len(messages) == 2
    for message, (name, K_d, B_d) in zip(
            messages, [("lateral", 225.0, 135.0), ("sagittal", 110.0, 50.0)], strict=True):
        assert f"{name} K_d {K_d:g}, B_d {B_d:g} has virtual damping ratio " \
               f"{_zeta(K_d, B_d):.2f} > 0.5" in message
        assert f"growing at {_growth(K_d, B_d):.2f} 1/s" in message
        # the inertia it used, and where it came from (the run's robot, not the defaults)
        assert f"I = m l^2 + 1 = {I:.2f} kg m^2 with this robot's m = {MASS:.2f} kg, " \
               f"l = {L:.3f} m" in message


@pytest.mark.parametrize(("compliant", "zeta"), [(False, 1.43), (True, 0.4)])
def test_no_warning_for_eq13_or_below_damping_ratio_one_half(compliant, zeta):
    """Eq. (13) at any gains, or eq. (12) at damping ratio 0.4 on both axes: no warning."""
    s = load_scenario("experiment_II_paper_gains")
    s.controller.compliant = compliant
    K_d = s.controller.K_d
    s.controller.B_d = [2.0 * zeta * math.sqrt(k * I) for k in K_d]
    with warnings.catch_warnings():
        warnings.simplefilter("error", AdmittanceStabilityWarning)
        params = controller_params_from_scenario(s, COM_B, MASS)
    assert params.admittance.compliant is compliant


@pytest.mark.parametrize("name", ["flat_balance", "flat_balance_rigid"])
def test_the_first_command_continues_the_posture_hold(name):
    """The robot starts at rest under a hold of its posture; the controller's first commands
    (the IK's first solutions) must be that posture with zero rate, on the series-elastic robot
    too, whose springs sag under gravity (its COM rests 0.8 cm behind the posture's in the
    rigid model).  A reference taken from the sagged pose stepped the hip pitch command by
    0.034 rad, with a 34 rad/s rate for one tick."""
    from pydrake.systems.analysis import Simulator

    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.robot import model as m

    loop = build_diagram(load_scenario(name))
    plant, robot = loop.plant, loop.robot_on_board.robot
    expected = m.desired_state_from_posture(plant, robot, loop.robot_on_board.posture)
    n = expected.size // 2
    simulator = Simulator(loop.diagram)
    pc = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    port = plant.get_desired_state_input_port(robot)
    for tick in range(6):  # the IK's state after 0-5 updates
        simulator.AdvanceTo(tick * 1e-3)
        desired = port.Eval(pc)
        if tick < 2:  # the F/T sensors read zero until the plant's first step: no response yet
            assert np.abs(desired[:n] - expected[:n]).max() < 1e-9, (tick, desired - expected)
            assert np.abs(desired[n:]).max() < 1e-6, (tick, desired[n:])
        else:  # then the admittance answers the measured torque: smoothly, no kick
            assert np.abs(desired[n:]).max() < 0.5, (tick, desired[n:])  # [rad/s]


def _slip_on_a_rolled_board(friction: float, contact: str = "point") -> float:
    """How far a foot slides [m] (``metrics.max_foot_slip``) when the board rolls to 10 deg at
    5 deg/s from 0.5 s and holds there until 4 s, with the experiments' controller."""
    from pydrake.systems.analysis import Simulator

    from slopebal_drake.diagram import build_diagram, collect_logs
    from slopebal_drake.metrics import max_foot_slip
    from slopebal_drake.scenario import scenario_from_yaml_text

    s = scenario_from_yaml_text(f"""
duration_s: 4.0
contact: {contact}
board: {{friction: {friction}, start_s: 0.5, ramp_in_s: 0.0,
         roll: {{ramp_to_deg: 10.0, ramp_rate_deg_s: 5.0}}}}
controller: {{K_d: [225.0, 400.0], B_d: [135.0, 120.0], compliant: false}}
""")
    loop = build_diagram(s)
    simulator = Simulator(loop.diagram)
    simulator.AdvanceTo(s.duration_s)
    return max_foot_slip(collect_logs(loop, simulator.get_context()))


@pytest.mark.parametrize("contact", ["point", "hydroelastic"])
@pytest.mark.parametrize("ratio, slides", [(0.85, True), (1.2, False)])
def test_the_feet_slide_down_a_board_steeper_than_the_friction_allows(ratio, slides, contact):
    """Coulomb: standing still on a plane tilted by theta takes a friction coefficient of at
    least tan(theta).  board.friction is the sole-board contact's coefficient (Drake combines
    the soles' and the board's, slopebal_drake.robot.board), so at 0.85 tan(10 deg) the robot
    slides off (measured: 0.42 m by 4 s, 0.41 m on the pads), and at 1.2 tan(10 deg) it
    stands, creeping by the contact solver's regularised stiction only (measured: 5.8 mm,
    4.9 mm on the pads; 0.2 mm at friction 1).
    Were the coefficient combined otherwise (the board's value alone, or the larger of the
    two), one of the two cases would turn."""
    slip = _slip_on_a_rolled_board(ratio * math.tan(math.radians(10.0)), contact)
    if slides:
        assert slip > 0.1, slip
    else:
        assert slip < 0.01, slip


# ---- an added delay on the admittance's torque (analysis only) -------------------------------


def test_an_added_tau_delay_delays_its_axis_only():
    """``admittance_tau_delay={"lateral": 3}``: the admittance's update at a tick reads the
    lateral F/T torque of 3 ticks earlier and the sagittal one of that tick (the loop the delay
    margin is about), once the delay's register has been refilled (5 ticks, see SensorDelay).

    Observed between ticks (after ``AdvanceTo(k T)``, the tick's events still to run) the ports
    show it one tick shifted: the plant's step runs first in a tick, and the controller's
    updates, the delay's shift among them, read the F/T after it, which the ports show only
    from then to the next tick.  So between ticks the sagittal input is the torque shown now,
    and the lateral one the torque shown n - 1 = 2 observations before."""
    from pydrake.systems.analysis import Simulator

    from slopebal_drake.diagram import build_diagram

    s = load_scenario("flat_balance")
    n, T = 3, s.controller.period_s
    loop = build_diagram(s, admittance_tau_delay={"lateral": n})
    ctrl, adm = loop.diagram.GetSubsystemByName("controller"), loop.controller.admittance
    simulator = Simulator(loop.diagram)
    root = simulator.get_mutable_context()
    measured, read = [], []
    for k in range(1, 40):
        simulator.AdvanceTo(k * T)  # the updates at k T run at the start of the next advance
        measured.append(ctrl.GetOutputPort("resultant.tau").Eval(ctrl.GetMyContextFromRoot(root)))
        read.append(adm.GetInputPort("tau").Eval(adm.GetMyContextFromRoot(root)))
    measured, read = np.array(measured), np.array(read)
    assert np.ptp(measured[5:], axis=0).min() > 1e-3  # the torque moves: a lag would show
    np.testing.assert_allclose(read[5:, 0], measured[5 - (n - 1):-(n - 1), 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(read[:, 1], measured[:, 1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("delay, field", [
    ({"roll": 3}, "axis 'roll' must be one of lateral, sagittal"),
    ({"sagittal": 0}, r"admittance_tau_delay\['sagittal'\] must be a whole number"),
    ({"sagittal": 2.5}, r"admittance_tau_delay\['sagittal'\] must be a whole number"),
])
def test_a_bad_tau_delay_is_refused_naming_it(delay, field):
    from slopebal_drake.diagram import build_diagram

    with pytest.raises(ValueError, match=field):
        build_diagram(load_scenario("flat_balance"), admittance_tau_delay=delay)


def test_a_tau_delay_and_an_opened_loop_are_refused_together():
    from slopebal_drake.diagram import build_diagram

    with pytest.raises(ValueError, match="choose one"):
        build_diagram(load_scenario("flat_balance"), admittance_tau_delay={"lateral": 2},
                      break_admittance_tau=True)
