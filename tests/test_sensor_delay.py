"""SensorDelay (sensing latency): a whole number of periods, starting from a held reading."""

import numpy as np
import pytest
from pydrake.systems.analysis import InitializeParams, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    LogVectorOutput,
    Sine,
    ZeroOrderHold,
)

from slopebal_drake.systems.sensor_delay import SensorDelay

T = 1e-3  # [s]
STEPS = 3


def _run(sampled: bool, n: int = 40):
    """(u, y) logged every T: u = 5 + 0.5 sin(30 t), through a zero-order hold when
    ``sampled`` (like the F/T's sampled reaction forces: 0 until the first step), and y the
    delayed signal."""
    builder = DiagramBuilder()
    sine = builder.AddSystem(Sine(np.array([0.5]), np.array([30.0]), np.array([0.0])))
    offset = builder.AddSystem(ConstantVectorSource([5.0]))
    add = builder.AddSystem(Adder(2, 1))
    builder.Connect(sine.get_output_port(0), add.get_input_port(0))
    builder.Connect(offset.get_output_port(), add.get_input_port(1))
    signal = add.get_output_port()
    if sampled:
        hold = builder.AddSystem(ZeroOrderHold(T, 1))
        builder.Connect(signal, hold.get_input_port())
        signal = hold.get_output_port()
    delay = builder.AddSystem(SensorDelay({"a": 1}, steps=STEPS, period=T))
    builder.Connect(signal, delay.GetInputPort("a"))
    u_log = LogVectorOutput(signal, builder, T)
    y_log = LogVectorOutput(delay.GetOutputPort("a"), builder, T)
    sim = Simulator(builder.Build())
    sim.AdvanceTo(n * T)
    ctx = sim.get_context()
    return u_log.FindLog(ctx).data()[0], y_log.FindLog(ctx).data()[0]


def test_the_delay_is_a_whole_number_of_periods():
    # Sampled at k T (as a controller block updating at k T reads it): u((k - 3) T).
    u, y = _run(sampled=False)
    assert y[STEPS + 2:] == pytest.approx(u[2:-STEPS], abs=1e-12)


def test_a_continuous_reading_is_held_until_the_delayed_ones_arrive():
    u, y = _run(sampled=False)
    assert y[:2] == pytest.approx([u[0], u[0]])  # the initial reading held, not zeros
    assert y[2:STEPS + 2] == pytest.approx([u[1]] * STEPS)  # refilled once, then shifted


def test_a_sampled_reading_that_is_zero_at_the_start_is_not_held_for_the_whole_delay():
    # The hold reads 0 until its first update: the register refills with the first real
    # reading after the initial instant, so zeros reach the output for two ticks (t = 0 and
    # T, as the undelayed signal has one), not for the delay's 3 + 1.
    u, y = _run(sampled=True)
    assert u[0] == 0.0 and u[1] == pytest.approx(5.0)
    np.testing.assert_array_equal(y[:2], [0.0, 0.0])
    assert y[2:STEPS + 2] == pytest.approx([u[1]] * STEPS)
    assert y[STEPS + 2:] == pytest.approx(u[2:-STEPS], abs=1e-12)


def test_fewer_than_one_step_is_refused():
    with pytest.raises(ValueError, match="steps must be >= 1"):
        SensorDelay({"a": 1}, steps=0, period=T)


def test_a_filled_register_is_not_refilled_and_reads_out_its_readings_first():
    # fill() stands for the initialization when a state is copied from an equilibrium: the
    # first shift after it must shift (output the filled reading for the whole delay), not
    # refill with the current input.
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource([7.0, -1.0]))
    delay = builder.AddSystem(SensorDelay({"a": 2}, steps=STEPS, period=T))
    builder.Connect(source.get_output_port(), delay.GetInputPort("a"))
    y_log = LogVectorOutput(delay.GetOutputPort("a"), builder, T)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    ctx.SetTime(0.5)
    delay.fill(delay.GetMyMutableContextFromRoot(ctx), [[1.0, 2.0]])
    sim = Simulator(diagram, ctx)
    sim.Initialize(InitializeParams(suppress_initialization_events=True))
    sim.AdvanceTo(0.5 + 10 * T)
    y = y_log.FindLog(ctx).data()
    # logged at 0.5 + k T, after k shifts: the filled samples for the delay's STEPS ticks
    np.testing.assert_array_equal(y[:, :STEPS], np.tile([[1.0], [2.0]], STEPS))
    np.testing.assert_array_equal(y[:, STEPS:], np.tile([[7.0], [-1.0]], 11 - STEPS))


def test_a_reading_of_the_wrong_size_is_refused():
    delay = SensorDelay({"a": 2}, steps=STEPS, period=T)
    with pytest.raises(ValueError, match="size 3 for a 2-signal"):
        delay.fill(delay.CreateDefaultContext(), [[1.0, 2.0, 3.0]])
