"""Runtime faults of a closed-loop run: injection, monitoring and their record (issue 8).

- :func:`injections_from_scenario` turns a scenario's ``faults:`` section into
  :class:`~slopebal_drake.sensors.faults.FaultInjection` objects, and :func:`connect_sensors`
  wires the sensors to the controller, through a
  :class:`~slopebal_drake.sensors.faults.SensorFaultInjector` when there are any.
- :func:`with_fault_monitoring` turns on the fault ports of the stateful blocks (the stateless
  ones always have them), so that every block of the controller exports ``<block>.fault`` and
  ``<block>.fault_count``; :data:`FAULT_CHANNELS` are the logged counts.
- :func:`fault_metrics` reads the logs of a run and says, per block, how many controller ticks
  saw a non-finite input (held outputs) and when the first one was logged; the IK's failures
  (held solutions) are reported the same way.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from slopebal_drake.controller import DEFLECTION_INPUT
from slopebal_drake.scenario import Scenario
from slopebal_drake.sensors.faults import FaultInjection, SensorFaultInjector

#: Controller blocks with a fault monitor (names in the controller sub-diagram).
FAULT_BLOCKS = ("resultant", "estimator", "filter", "compensator", "admittance")
#: Blocks with a fault monitor that only an option adds (``sag``: ``ControllerParams.sag``);
#: logged and reported when the controller has them.
OPTIONAL_FAULT_BLOCKS = ("sag",)

#: Logged channels: ``<block>_fault_count`` -> the controller's exported port.
FAULT_CHANNELS = {f"{b}_fault_count": f"{b}.fault_count"
                  for b in (*FAULT_BLOCKS, *OPTIONAL_FAULT_BLOCKS)}


def injections_from_scenario(s: Scenario) -> list[FaultInjection]:
    """The scenario's ``faults:`` as injections (a noise fault without a seed uses the
    scenario's seed, offset by its position in the list)."""
    return [
        FaultInjection(
            signal=f.signal, kind=f.kind, start=f.start_s, duration=f.duration_s,
            magnitude=f.magnitude, components=tuple(f.components),
            seed=(s.seed + 10 + i) if f.seed is None else f.seed,
        )
        for i, f in enumerate(s.faults)
    ]


def connect_sensors(builder, sensors, controller_diagram,
                    injections=()) -> SensorFaultInjector | None:
    """Connect the sensors' outputs to the controller's sensor inputs.

    The controller reads :data:`~slopebal_drake.sensors.faults.ALWAYS_READ`, and ``deflection``
    when it has that input (the spring-sag compensation).  With ``injections``, a
    :class:`SensorFaultInjector` named ``fault_injector`` sits between them (returned); without,
    the sensors are connected directly (None is returned).
    """
    sources = {
        "wrench_left": sensors.ft.GetOutputPort("wrench_left"),
        "wrench_right": sensors.ft.GetOutputPort("wrench_right"),
        "imu_orientation": sensors.imu.GetOutputPort("orientation"),
        "q": sensors.encoders.GetOutputPort("q"),
    }
    if controller_diagram.HasInputPort(DEFLECTION_INPUT):  # spring-sag compensation
        sources[DEFLECTION_INPUT] = sensors.encoders.GetOutputPort("deflection")
    names = tuple(sources)
    injector = None
    if injections:
        injector = builder.AddNamedSystem("fault_injector",
                                          SensorFaultInjector(injections, signals=names))
        for name in names:
            builder.Connect(sources[name], injector.GetInputPort(name))
        sources = {name: injector.GetOutputPort(name) for name in names}
    for name in names:
        builder.Connect(sources[name], controller_diagram.GetInputPort(name))
    return injector


def with_fault_monitoring(params):
    """``params`` (a ``ControllerParams``) with the stateful blocks' fault monitors on."""
    return dataclasses.replace(
        params,
        estimator=dataclasses.replace(params.estimator, fault_monitor=True),
        filter=dataclasses.replace(params.filter, fault_monitor=True),
        admittance=dataclasses.replace(params.admittance, fault_monitor=True),
    )


def _count_record(t: np.ndarray, count: np.ndarray) -> dict:
    hit = np.flatnonzero(count > 0)
    return {
        "ticks": int(count[-1]) if count.size else 0,
        "first_time_s": float(t[hit[0]]) if hit.size else None,
    }


def fault_metrics(logs: dict) -> dict:
    """Where and when the run's blocks held their outputs.

    Returns:
        ``{"faults": {block: {"ticks", "first_time_s"}}, "first_fault_time_s"}``: for every
        block of :data:`FAULT_BLOCKS` (and of :data:`OPTIONAL_FAULT_BLOCKS`, when present),
        the number of controller ticks with a non-finite input and the first logged time its
        count was non-zero (within one log period after the fault; None if there was none),
        and ``ik``: the same for the IK's failed solves; ``first_fault_time_s`` is the
        earliest of them (None without faults).  Blocks whose channel is missing from ``logs``
        are left out.
    """
    t = np.asarray(logs["t"])
    out = {}
    for block in (*FAULT_BLOCKS, *OPTIONAL_FAULT_BLOCKS):
        channel = f"{block}_fault_count"
        if channel in logs:
            out[block] = _count_record(t, np.asarray(logs[channel])[0])
    if "ik_failures" in logs:
        out["ik"] = _count_record(t, np.asarray(logs["ik_failures"])[0])
    times = [r["first_time_s"] for r in out.values() if r["first_time_s"] is not None]
    return {"faults": out, "first_fault_time_s": min(times) if times else None}
