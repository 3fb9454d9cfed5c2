"""Scenarios: what one simulated experiment is, as typed dataclasses loaded from YAML.

A scenario file is loaded with ``pydrake.common.yaml.yaml_load_typed`` into :class:`Scenario`;
unknown keys and wrong types are errors there, and :func:`validate` then checks every value's
range.  Every error is a :class:`ScenarioError` (a ``ValueError``) whose one-line message names
the field, as a dotted path such as ``controller.K_d``, and the allowed range.

The paper's three experiments ship as ``experiment_I.yaml``, ``experiment_II.yaml`` and
``experiment_III.yaml`` in ``slopebal_drake/scenarios/``; :func:`load_scenario` takes either one
of those names or a path to a YAML file.

Angles in scenario files are in degrees (people write them), everything else in SI units.
Two-axis values are ordered ``[x, y]`` = ``[lateral (about x), sagittal (about y)]``.
"""



import dataclasses
import math
import re
import types
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_load, yaml_load_typed

from slopebal_drake.robot.model import FRICTION as _SOLE_FRICTION

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
# imu_pi and cop_integral are baselines (slopebal_drake.systems.imu_pi_estimator, ...).
ESTIMATOR_MODES = ("logic", "always_update", "none", "imu_pi", "cop_integral")
MAX_LATENCY_S = 0.05  # sensors.latency_s bound [s]
LATENCY_SIGNALS = ("ft", "imu", "encoders")  # what sensors.latency_signals may list
#: controller.ik_newton_tol's allowed range [m, rad]: from the analysis's tolerance to half the
#: IK's accepted COM error (ComIkParams.check_com_tol, 2e-4).
IK_NEWTON_TOL_RANGE = (1e-12, 1e-4)
#: controller.ik_velocity's choices (com_inverse_kinematics.VELOCITY_MODES).
IK_VELOCITY_MODES = ("backward_difference", "zero", "lowpass")
ROBOT_VARIANTS = ("series_elastic", "rigid")
CONTACT_MODELS = ("point", "hydroelastic")
# The board's commanded angles are kept within +-30 deg (validate); its joints have no
# position limits of their own (slopebal_drake.robot.board).
BOARD_LIMIT_DEG = 30.0
# board.friction's upper bound: Drake combines the soles' coefficient (robot.model.FRICTION,
# 1.0 in the URDF) with the board's as their harmonic mean, which stays below twice the soles'
# (slopebal_drake.robot.board); 1.5 is already stickier than rubber on wood.
BOARD_FRICTION_MAX = min(1.5, 1.99 * _SOLE_FRICTION)
# The two-foot support polygon in B [m] (paper Fig. 6).
POLYGON_X = (-0.06, 0.13)
POLYGON_Y = (-0.123, 0.123)
# Injectable sensor faults (slopebal_drake.sensors.faults): signal -> size, and the kinds.
FAULT_SIGNALS = {"wrench_left": 6, "wrench_right": 6, "imu_orientation": 4, "q": 23,
                 "deflection": 23}  # deflection: read only with controller.sag_compensation
FAULT_KINDS = ("dropout", "spike", "nan", "inf", "noise")


def latency_signals(sensors) -> tuple[str, ...]:
    """The sensors ``sensors.latency_s`` delays, from ``sensors.latency_signals``
    (:class:`ScenarioError` unless a non-empty, repeat-free, comma-separated subset of
    :data:`LATENCY_SIGNALS`)."""
    names = tuple(v.strip() for v in str(sensors.latency_signals).split(","))
    if any(v not in LATENCY_SIGNALS for v in names) or len(set(names)) != len(names):
        raise ScenarioError(
            f"sensors.latency_signals must be a comma-separated list of "
            f"{', '.join(LATENCY_SIGNALS)}, each at most once (got {sensors.latency_signals!r})")
    return names


class ScenarioError(ValueError):
    """A scenario field is missing, of the wrong type, or out of range."""


class IgnoredSettingWarning(UserWarning):
    """A scenario file sets a field of a section that is off (its ``enabled`` is false)."""


@dataclass
class Sinusoid:
    """One sinusoidal component ``a sin(2 pi t / period + phase)`` of a board axis profile."""

    amplitude_deg: float = 0.0  # peak amplitude (half the peak-to-peak) [deg]
    period_s: float = 2.8  # [s]
    phase_deg: float = 0.0  # [deg]


@dataclass
class AxisProfile:
    """Commanded angle of one board axis: offset plus sinusoids, plus a ramp to a constant slope.

    ``angle(t) = s(t') (offset + sum_k a_k sin(2 pi t' / P_k + phi_k)) + ramp(t')`` with
    ``t' = t - start`` and ``s`` the board's smooth ramp-in (0 to 1); ``ramp`` is 0 unless
    ``ramp_to_deg`` is set, then a ramp from 0 to that angle at ``ramp_rate_deg_s`` (smoothed at
    both ends), then held (:func:`slopebal_drake.robot.board.evaluate_profile`).
    """

    offset_deg: float = 0.0  # [deg]
    sinusoids: list[Sinusoid] = field(default_factory=list)
    ramp_to_deg: float | None = None  # [deg]; None = no ramp
    ramp_rate_deg_s: float = 2.0  # [deg/s]


@dataclass
class BoardScenario:
    """The tilting board's motion: roll (about x) and pitch (about y)."""

    roll: AxisProfile = field(default_factory=AxisProfile)
    pitch: AxisProfile = field(default_factory=AxisProfile)
    start_s: float = 1.0  # profile starts here; before it the board is flat [s]
    ramp_in_s: float = 1.4  # smooth (smoothstep) ramp-in of the whole profile [s]
    # Coulomb friction coefficient (static = dynamic) between the soles and the board [-], in
    # (0, BOARD_FRICTION_MAX]; the data sheet's Gazebo value by default.  A robot on a board
    # tilted by theta needs at least tan(theta) not to slide (0.25 at Experiment II's 14 deg).
    # It is the board surface's, so it also changes what else touches the board (a fallen
    # torso), by Drake's combination with that body's own coefficient.
    friction: float = 1.0


@dataclass
class ImpactScenario:
    """Experiment I's pendulum: a bob on a rod, released from rest, striking the torso."""

    enabled: bool = False
    mass_kg: float = 5.0  # bob mass [kg]
    length_m: float = 0.75  # pivot to bob centre [m]
    release_angle_deg: float = 25.0  # from the vertical [deg]
    impact_angle_deg: float = 5.0  # from the vertical, at contact [deg]
    target_height_m: float = 0.80  # strike point above the sole plane [m]
    direction: str = "front"  # "front": pushes the robot backward; "back": forward
    release_time_s: float = 1.0  # [s]
    # The bob touches the standing robot impact_angle_deg from its vertical, so after the strike
    # it hangs against the torso.  catch: the experimenter takes it back to the release angle
    # catch_delay_s after the (computed) impact time, so it no longer leans on the robot.
    catch: bool = False
    catch_delay_s: float = 0.5  # [s]


@dataclass
class BottleScenario:
    """Experiment III's bottle: a free cylinder standing on a tray on the waist."""

    enabled: bool = False
    mass_kg: float = 0.5  # [kg]
    height_m: float = 0.20  # [m]
    radius_m: float = 0.035  # [m]


@dataclass
class SensorNoise:
    """Sensor noise (Gaussian, seeded with the scenario's seed) and constant biases."""

    ft_force_std_n: float = 0.0  # [N]
    ft_torque_std_nm: float = 0.0  # [N m]
    ft_force_bias_n: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # sensor frame
    imu_angle_std_rad: float = 0.0  # [rad]
    imu_bias_rad: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # [rad] r/p/y
    encoder_std_rad: float = 0.0  # [rad]
    # The springs' deflection sensors [rad] (series-elastic joints only; read only by
    # controller.sag_compensation, so it needs that enabled).
    deflection_std_rad: float = 0.0
    # Sensing latency: every signal the controller reads arrives this late [s], a whole number
    # of controller periods (0 = none).
    latency_s: float = 0.0
    # Which sensors latency_s delays: a comma-separated subset of LATENCY_SIGNALS ("ft" alone
    # is the F/T delay of the full robot's delay margin; "encoders" includes the deflections).
    latency_signals: str = "ft,imu,encoders"


@dataclass
class FaultScenario:
    """One sensor fault injected between the sensors and the controller (reliability tests).

    ``kind``: ``dropout`` (the components read zero), ``spike`` (``magnitude`` is added),
    ``nan`` / ``inf`` (they read NaN / inf), ``noise`` (Gaussian noise of standard deviation
    ``magnitude``, seeded).  Active for ``start_s <= t < start_s + duration_s``.
    """

    # "wrench_left" | "wrench_right" | "imu_orientation" | "q" | "deflection" (the springs'
    # deflections [rad]: only with controller.sag_compensation.enabled, which reads them)
    signal: str = "wrench_left"
    kind: str = "dropout"  # see FAULT_KINDS
    start_s: float = 1.0  # [s]
    duration_s: float = 0.01  # [s]
    magnitude: float = 0.0  # spike value or noise std (signal units: N m, N, -, rad)
    components: list[int] = field(default_factory=list)  # affected indices; empty = all
    seed: int | None = None  # noise seed; None = the scenario's seed


@dataclass
class SagCompensationScenario:
    """Spring-sag compensation (not in the paper; off by default): the series-elastic
    joints' measured deflection, low-passed, taken off the motor targets
    (:class:`~slopebal_drake.systems.spring_sag_compensator.SpringSagCompensator`)."""

    enabled: bool = False
    time_constant_s: float = 1.0  # low-pass time constant [s], > 0
    gain: float = 1.0  # fraction of the filtered deflection compensated, in [0, 1]


@dataclass
class ControllerScenario:
    """The controller's parameters (defaults are the paper's, Section III)."""

    # "logic" | "always_update" | "none" (flat assumption) | "imu_pi" | "cop_integral"
    # (the two baselines); ESTIMATOR_MODES
    estimator_mode: str = "logic"
    K_d: list[float] = field(default_factory=lambda: [225.0, 110.0])  # [x, y] [N m/rad]
    B_d: list[float] = field(default_factory=lambda: [135.0, 50.0])  # [x, y] [N m s/rad]
    K_s: list[float] | None = None  # [x, y] [N m/rad]; None = identified value of the variant
    filter_cutoff_hz: float = 8.0  # [Hz]
    cop_region: list[float] = field(
        default_factory=lambda: [-0.03, 0.10, -0.095, 0.095]
    )  # [x-, x+, y-, y+] in B [m]
    period_s: float = 1e-3  # controller period T [s]
    compliant: bool = True  # eq. (12) (True) or the stiff formula (13)
    # Model error: the controller's mass m (eq. 14) is (1 + mass_error) times the simulated
    # robot's mass (the robot itself is unchanged).
    mass_error: float = 0.0
    # Spring-sag compensation after the IK (a what-if beyond the paper; off by default).
    sag_compensation: SagCompensationScenario = field(default_factory=SagCompensationScenario)
    # The COM IK's Newton residual tolerance [m, rad] (ComIkParams.newton_tol; not the paper's,
    # an implementation setting), within IK_NEWTON_TOL_RANGE.  On a 20 deg slope 1e-6 leaves a
    # 0.8 mm, 136 Hz lateral COP ripple that 1e-10 does not (docs/stability.md); on level
    # ground the two give the same Experiment II to 3 decimals, 2-3 % slower.
    ik_newton_tol: float = 1e-6
    # The velocity reference v_d the IK sends the joint controllers (ComIkParams.velocity, one
    # of IK_VELOCITY_MODES): "backward_difference" of q_d (the default), "zero" (position
    # references only, a what-if), or "lowpass" (the difference low-passed at
    # ik_velocity_cutoff_hz [Hz], in (0, 1 / (2 period_s)); a what-if).
    ik_velocity: str = "backward_difference"
    ik_velocity_cutoff_hz: float = 20.0


@dataclass
class SpringScaleScenario:
    """Multipliers of the series-elastic robot's spring stiffness (data sheet: 1), per group.

    A what-if, not COMAN: e.g. how stiff the joints would have to be for an impact. ``legs``:
    hip pitch, knee, ankle pitch; ``waist``: waist pitch and yaw; ``arms``: shoulder pitch and
    roll, elbow. The mutable twin of ``slopebal_drake.robot.model.SpringScale``, which is
    frozen (hashable, for the rest-pose cache) and so cannot be loaded by ``yaml_load_typed``
    (it assigns the fields one by one).
    """

    legs: float = 1.0
    waist: float = 1.0
    arms: float = 1.0


@dataclass
class Scenario:
    """One experiment: robot, board, extra bodies, controller, sensors, and how long."""

    name: str = "custom"
    description: str = ""
    duration_s: float = 10.0  # [s]
    seed: int = 0
    robot_variant: str = "series_elastic"  # "series_elastic" | "rigid"
    spring_scale: SpringScaleScenario = field(default_factory=SpringScaleScenario)
    contact: str = "point"  # "point" | "hydroelastic"
    time_step_s: float = 1e-3  # plant time step [s]
    # Experiment I runs the same impact once per estimator mode listed here; empty = once.
    compare_estimator_modes: list[str] = field(default_factory=list)
    board: BoardScenario = field(default_factory=BoardScenario)
    impact: ImpactScenario = field(default_factory=ImpactScenario)
    bottle: BottleScenario = field(default_factory=BottleScenario)
    sensors: SensorNoise = field(default_factory=SensorNoise)
    controller: ControllerScenario = field(default_factory=ControllerScenario)
    # Sensor faults injected during the run (none by default); see FaultScenario.
    faults: list[FaultScenario] = field(default_factory=list)


def builtin_scenarios() -> list[str]:
    """Names of the scenarios that ship with the package."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario from a shipped name (``experiment_II``) or a YAML path.

    Raises:
        ScenarioError: unknown name, missing file, unknown key, wrong type, or a value out of
            range; the message names the field.
    """
    path, text = read_named_yaml(name_or_path, SCENARIO_DIR, "scenario", builtin_scenarios,
                                 ScenarioError)
    try:
        return scenario_from_yaml_text(text)
    except ScenarioError as e:
        raise ScenarioError(f"{path.name}: {e}") from None


def read_named_yaml(name_or_path: str | Path, folder: Path, kind: str, names, error):
    """``(path, text)`` of a shipped ``kind`` file (a name without a suffix: ``folder/NAME.yaml``)
    or of a YAML path; anything else raises ``error`` (an exception class) in one line: an
    unknown name (listing ``names()``), a missing or unreadable file, text that is not UTF-8."""
    text = str(name_or_path)
    path = Path(text)
    if not path.suffix:
        candidate = folder / f"{text}.yaml"
        if not candidate.is_file():
            raise error(f"unknown {kind} {text!r}: choose one of {', '.join(names())} or give "
                        "a path to a .yaml file")
        path = candidate
    if not path.is_file():
        raise error(f"{kind} file not found: {path}")
    try:
        return path, path.read_text()
    except OSError as e:
        raise error(f"{kind} file {path} cannot be read: {e.strerror}") from None
    except UnicodeDecodeError:
        raise error(f"{kind} file {path} is not UTF-8 text (a YAML file)") from None


def scenario_from_yaml_text(text: str) -> Scenario:
    """Like :func:`load_scenario`, from YAML text (for tests and notebooks)."""
    try:
        raw = yaml_load(data=text) if text.strip() else {}
    except Exception as e:  # the YAML parser's own error types vary
        raise ScenarioError(f"not valid YAML: {one_line(e)}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError("a scenario must be a YAML mapping of field: value")
    _check_duplicate_keys(text)
    check_yaml_types("", raw, Scenario)
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text) if raw else Scenario()
    except (RuntimeError, ValueError, TypeError, AssertionError) as e:
        raise ScenarioError(one_line(e)) from None
    validate(scenario)
    for field_path, value, section in ignored_settings(scenario):
        warnings.warn(IgnoredSettingWarning(
            f"{field_path} = {value!r} is set but {section}.enabled is false, so the run "
            f"ignores it (set {section}.enabled: true to use it)"), stacklevel=2)
    return scenario


def ignored_settings(s: Scenario) -> list[tuple[str, object, str]]:
    """The fields a run would ignore: ``(field path, value, section path)`` for every field
    (at any depth) that differs from its default inside a section whose ``enabled`` is false.

    ``slopebal scenario`` prints disabled sections with their defaults, so its output loads
    without one; a value changed there (``impact.mass_kg: 3.0`` with the impact off) is one.
    """
    found = []

    def changed(obj, default, path):
        for f in dataclasses.fields(obj):
            value, value0 = getattr(obj, f.name), getattr(default, f.name)
            if dataclasses.is_dataclass(value) and dataclasses.is_dataclass(value0):
                yield from changed(value, value0, f"{path}.{f.name}")
            elif value != value0:
                yield f"{path}.{f.name}", value

    def walk(obj, path):
        for f in dataclasses.fields(obj):
            value, sub = getattr(obj, f.name), f"{path}{f.name}"
            if not dataclasses.is_dataclass(value):
                continue
            if getattr(value, "enabled", True) is False:
                found.extend((p, v, sub) for p, v in changed(value, type(value)(), sub)
                             if p != f"{sub}.enabled")
            else:
                walk(value, f"{sub}.")

    walk(s, "")
    return found


def _check_duplicate_keys(text: str) -> None:
    """A field given twice is an error (YAML would silently keep the last value)."""
    import yaml  # PyYAML, a pydrake dependency

    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return  # not reached: the text was parsed before

    def walk(node, path: str) -> None:
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, value in node.value:
                key = str(key_node.value)
                name = f"{path}.{key}" if path else key
                if key in seen:
                    raise ScenarioError(f"field {name} is given twice: each field may appear "
                                        "once")
                seen.add(key)
                walk(value, name)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                walk(item, f"{path}[{i}]")

    walk(root, "")


_TYPE_NAMES = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}
_NUMBER_TEXT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")


def number_text_hint(value) -> str:
    """How to write ``value`` as a number, if it is text that reads as one; else ``""``.

    The YAML parser (PyYAML, YAML 1.1) takes an exponent for a number only with a decimal point
    and a signed exponent (``1.0e-3``, ``1.0e+3``): ``1e-3`` or ``1.0e3`` is text, and would be
    refused as "not a number" with no reason given.
    """
    text = value.strip() if isinstance(value, str) else ""
    if not _NUMBER_TEXT.fullmatch(text):
        return ""
    mantissa, _, exponent = text.lower().partition("e")
    if exponent:
        mantissa = mantissa if "." in mantissa else f"{mantissa}.0"
        exponent = exponent if exponent[0] in "+-" else f"+{exponent}"
        if f"{mantissa}e{exponent}" != text.lower():
            return f"; YAML reads {text} as text: write {mantissa}e{exponent}"
    return "; write the number without quotes"


def check_yaml_types(prefix: str, raw: dict, schema, error=None) -> None:
    """Check raw YAML data against a dataclass schema before ``yaml_load_typed`` reads it.

    ``yaml_load_typed``'s own messages often do not name the field; this walks the data and
    raises ``error`` (default :class:`ScenarioError`) with the dotted field path for the first
    unknown field or value of the wrong type.  Shared by scenarios and study specs.
    """
    error = ScenarioError if error is None else error
    hints = typing.get_type_hints(schema)
    for key, value in raw.items():
        if key not in hints:
            raise error(f"unknown field {prefix}{key}: allowed fields are {', '.join(hints)}")
        _check_value(f"{prefix}{key}", value, hints[key], error)


def _check_value(path: str, value, annotation, error) -> None:
    """Raise ``error`` naming ``path`` if ``value`` does not fit ``annotation``."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return
        options = [a for a in args if a is not type(None)]
        if len(options) > 1:  # e.g. a study's ``set`` values: float | str
            for option in options:
                try:
                    _check_value(path, value, option, error)
                    return
                except error:
                    pass
            kinds = " or ".join(_TYPE_NAMES.get(a, str(a)) for a in options)
            raise error(f"{path} must be {kinds} (got {value!r})")
        annotation = options[0]
        origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            raise error(f"{path} must be a mapping of the fields of "
                        f"{annotation.__name__} (got {value!r})")
        check_yaml_types(path + ".", value, annotation, error)
    elif origin is list:
        if not isinstance(value, list):
            raise error(f"{path} must be a list (got {value!r})")
        for i, item in enumerate(value):
            _check_value(f"{path}[{i}]", item, args[0], error)
    elif origin is dict:
        if not isinstance(value, dict):
            raise error(f"{path} must be a mapping of key: value (got {value!r})")
        for k, v in value.items():
            _check_value(f"{path}.{k}", v, args[1], error)
    elif annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise error(f"{path} must be a number (got {value!r}{number_text_hint(value)})")
    elif annotation in (int, str, bool):
        if isinstance(value, bool) != (annotation is bool) or not isinstance(value, annotation):
            raise error(f"{path} must be {_TYPE_NAMES[annotation]} (got {value!r})")


def with_overrides(scenario: Scenario, **changes) -> Scenario:
    """A copy of ``scenario`` with top-level fields replaced, validated again."""
    new = dataclasses.replace(scenario, **changes)
    validate(new)
    return new


def one_line(e: Exception) -> str:
    """An exception's message on one line (its whitespace runs, newlines included, as one
    space): the form every error message of the CLI takes."""
    return " ".join(str(e).split())


def _finite(path: str, value) -> None:
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)) and not math.isfinite(value):
        raise ScenarioError(f"{path} must be a finite number (got {value})")


def _walk_finite(prefix: str, obj) -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        path = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            _walk_finite(path + ".", value)
        elif isinstance(value, list):
            for i, item in enumerate(value):
                if dataclasses.is_dataclass(item):
                    _walk_finite(f"{path}[{i}].", item)
                else:
                    _finite(f"{path}[{i}]", item)
        else:
            _finite(path, value)


def _positive(path: str, value: float) -> None:
    if not value > 0:
        raise ScenarioError(f"{path} must be > 0 (got {value})")


def _non_negative(path: str, value: float) -> None:
    if not value >= 0:
        raise ScenarioError(f"{path} must be >= 0 (got {value})")


def _choice(path: str, value: str, allowed) -> None:
    if value not in allowed:
        raise ScenarioError(f"{path} must be one of {', '.join(allowed)} (got {value!r})")


def _pair(path: str, value) -> None:
    if value is None or len(value) != 2:
        raise ScenarioError(f"{path} must be a list of 2 numbers [x, y] (got {value})")


def _board_peak_deg(axis: AxisProfile) -> float:
    """A bound [deg] on ``|angle|`` of the profile ``s(t) (offset + sum of sinusoids) + ramp(t)``
    (:func:`slopebal_drake.robot.board.evaluate_profile`): the sinusoids are added to the ramp,
    not replaced by it.  ``s`` rises from 0 to 1 and the ramp moves monotonically from 0 to
    ``ramp_to``, so ``s offset + ramp`` is largest at a corner of that box."""
    ramp = axis.ramp_to_deg or 0.0
    base = max(abs(axis.offset_deg), abs(ramp), abs(axis.offset_deg + ramp))
    return base + sum(abs(s.amplitude_deg) for s in axis.sinusoids)


def _validate_spring_scale(s: Scenario) -> None:
    from slopebal_drake.robot.model import SpringScale

    scale = s.spring_scale
    try:  # the model's own range check, "spring_scale.<group> must be in (0, 20] (got ...)"
        SpringScale(**dataclasses.asdict(scale))
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    for group, value in dataclasses.asdict(scale).items():
        if value != 1.0 and s.robot_variant != "series_elastic":
            raise ScenarioError(
                f"spring_scale.{group} must be 1 for robot_variant {s.robot_variant!r}, which "
                f"has no springs (got {value:g})")
        if value != 1.0 and s.controller.compliant and s.controller.K_s is None:
            raise ScenarioError(
                f"spring_scale.{group} = {value:g} needs controller.K_s (eq. (12) would use "
                "the K_s identified for the data sheet's springs; identify_K_s takes a "
                "spring_scale)")


def validate(s: Scenario) -> None:
    """Check every field's range; raise :class:`ScenarioError` naming the first bad field."""
    _walk_finite("", s)
    _positive("duration_s", s.duration_s)
    _positive("time_step_s", s.time_step_s)
    if s.time_step_s > 5e-3:
        raise ScenarioError(f"time_step_s must be in (0, 0.005] s (got {s.time_step_s})")
    if s.seed < 0:
        raise ScenarioError(f"seed must be >= 0 (got {s.seed})")
    _choice("robot_variant", s.robot_variant, ROBOT_VARIANTS)
    _validate_spring_scale(s)
    _choice("contact", s.contact, CONTACT_MODELS)
    for i, mode in enumerate(s.compare_estimator_modes):
        _choice(f"compare_estimator_modes[{i}]", mode, ESTIMATOR_MODES)
        if mode in s.compare_estimator_modes[:i]:  # its logs and metrics would overwrite
            raise ScenarioError(f"compare_estimator_modes[{i}]: {mode!r} is listed twice; each "
                                "mode may appear once")
    if len(s.compare_estimator_modes) > 1 and not s.impact.enabled:
        # Only an impact run reports per-mode variants; another kind would report the first
        # mode's metrics under a fall any mode had.
        raise ScenarioError(
            f"compare_estimator_modes lists {len(s.compare_estimator_modes)} modes, but only an "
            "impact scenario (impact.enabled: true) compares modes in one run; set "
            "controller.estimator_mode and run each mode as its own scenario")

    b = s.board
    if not 0.0 < b.friction <= BOARD_FRICTION_MAX:
        raise ScenarioError(f"board.friction must be in (0, {BOARD_FRICTION_MAX:g}] (got "
                            f"{b.friction})")
    _non_negative("board.start_s", b.start_s)
    _non_negative("board.ramp_in_s", b.ramp_in_s)
    if b.start_s == 0.0 and b.ramp_in_s == 0.0:
        # Then the profile is in full at t = 0 (board.evaluate_profile; a ramp starts at 0).
        # The robot is placed in its flat-ground balanced posture, perpendicular to the board:
        # on a board tilted by 2 deg it falls within 0.4 s, which would read as the
        # controller's failure.
        at_start = {name: getattr(b, name).offset_deg + sum(
            sin.amplitude_deg * math.sin(math.radians(sin.phase_deg))
            for sin in getattr(b, name).sinusoids) for name in ("roll", "pitch")}
        tilted = {name: a for name, a in at_start.items() if abs(a) > 1e-9}
        if tilted:
            angles = ", ".join(f"{name} {a:g} deg" for name, a in tilted.items())
            raise ScenarioError(
                f"board: the board starts tilted ({angles} at t = 0, with board.start_s and "
                "board.ramp_in_s both 0), but the robot starts in its flat-ground posture; set "
                "board.start_s > 0 or board.ramp_in_s > 0 so that the board tilts after the start")
    for axis_name in ("roll", "pitch"):
        axis = getattr(b, axis_name)
        prefix = f"board.{axis_name}"
        for i, sin in enumerate(axis.sinusoids):
            _positive(f"{prefix}.sinusoids[{i}].period_s", sin.period_s)
        _positive(f"{prefix}.ramp_rate_deg_s", axis.ramp_rate_deg_s)
        peak = _board_peak_deg(axis)
        if peak > BOARD_LIMIT_DEG:
            raise ScenarioError(
                f"{prefix}: peak angle {peak:g} deg (offset, ramp and sinusoids added) exceeds "
                f"the board's range [-{BOARD_LIMIT_DEG:g}, {BOARD_LIMIT_DEG:g}] deg"
            )

    im = s.impact
    _positive("impact.mass_kg", im.mass_kg)
    _positive("impact.length_m", im.length_m)
    if not 0 <= im.impact_angle_deg < im.release_angle_deg <= 90:
        raise ScenarioError(
            "impact.release_angle_deg and impact.impact_angle_deg must satisfy "
            f"0 <= impact < release <= 90 deg (got {im.release_angle_deg}, {im.impact_angle_deg})"
        )
    if not 0.3 <= im.target_height_m <= 0.95:
        raise ScenarioError(
            f"impact.target_height_m must be in [0.3, 0.95] m, on the torso (got "
            f"{im.target_height_m})"
        )
    _choice("impact.direction", im.direction, ("front", "back"))
    _non_negative("impact.release_time_s", im.release_time_s)
    _positive("impact.catch_delay_s", im.catch_delay_s)

    bo = s.bottle
    _positive("bottle.mass_kg", bo.mass_kg)
    _positive("bottle.height_m", bo.height_m)
    _positive("bottle.radius_m", bo.radius_m)
    if bo.radius_m > 0.06:
        raise ScenarioError(f"bottle.radius_m must be in (0, 0.06] m to fit the tray (got "
                            f"{bo.radius_m})")

    n = s.sensors
    for name in ("ft_force_std_n", "ft_torque_std_nm", "imu_angle_std_rad", "encoder_std_rad",
                 "deflection_std_rad"):
        _non_negative(f"sensors.{name}", getattr(n, name))
    if n.deflection_std_rad and not s.controller.sag_compensation.enabled:
        raise ScenarioError(
            "sensors.deflection_std_rad needs controller.sag_compensation.enabled = true: only "
            f"the spring-sag compensation reads the deflections (got {n.deflection_std_rad} with "
            "it disabled)"
        )
    if len(n.ft_force_bias_n) != 3:
        raise ScenarioError("sensors.ft_force_bias_n must be a list of 3 numbers [N]")
    if len(n.imu_bias_rad) != 3:
        raise ScenarioError("sensors.imu_bias_rad must be a list of 3 numbers [rad]")
    steps = n.latency_s / s.controller.period_s if s.controller.period_s > 0 else 0.0
    if not (0 <= n.latency_s <= MAX_LATENCY_S and abs(steps - round(steps)) < 1e-6):
        raise ScenarioError(
            f"sensors.latency_s must be in [0, {MAX_LATENCY_S:g}] s and a whole number of "
            f"controller periods ({s.controller.period_s:g} s) (got {n.latency_s})"
        )
    latency_signals(n)

    c = s.controller
    _choice("controller.estimator_mode", c.estimator_mode, ESTIMATOR_MODES)
    _positive("controller.period_s", c.period_s)
    if not -0.5 <= c.mass_error <= 0.5:
        raise ScenarioError(f"controller.mass_error must be in [-0.5, 0.5] (got {c.mass_error})")
    _choice("controller.ik_velocity", c.ik_velocity, IK_VELOCITY_MODES)
    nyquist = 0.5 / c.period_s
    if not 0.0 < c.ik_velocity_cutoff_hz < nyquist:  # also rejects nan
        raise ScenarioError(f"controller.ik_velocity_cutoff_hz must be in (0, {nyquist:g}) Hz "
                            f"(below the controller's Nyquist frequency; got "
                            f"{c.ik_velocity_cutoff_hz})")
    lo, hi = IK_NEWTON_TOL_RANGE
    if not lo <= c.ik_newton_tol <= hi:  # also rejects nan
        raise ScenarioError(f"controller.ik_newton_tol must be in [{lo:g}, {hi:g}] (m, rad; "
                            f"got {c.ik_newton_tol})")
    _pair("controller.K_d", c.K_d)
    _pair("controller.B_d", c.B_d)
    for i in range(2):
        _positive(f"controller.K_d[{i}]", c.K_d[i])
        _positive(f"controller.B_d[{i}]", c.B_d[i])
    if c.K_s is not None:
        _pair("controller.K_s", c.K_s)
        for i in range(2):
            _positive(f"controller.K_s[{i}]", c.K_s[i])
            if c.K_d[i] >= c.K_s[i]:
                raise ScenarioError(
                    f"controller.K_d[{i}] must be < controller.K_s[{i}] = {c.K_s[i]:g} N m/rad "
                    f"(got {c.K_d[i]:g}): the paper's design condition K_d < K_s"
                )
    else:  # the robot variant's identified K_s
        from slopebal_drake.systems.discrete_admittance import K_S_IDENTIFIED

        K_s = K_S_IDENTIFIED[s.robot_variant]
        for i in range(2):
            if c.K_d[i] >= K_s[i]:
                raise ScenarioError(
                    f"controller.K_d[{i}] must be < {K_s[i]:g} N m/rad, the identified K_s of "
                    f"the {s.robot_variant} robot (got {c.K_d[i]:g}): the paper's design "
                    "condition K_d < K_s"
                )
    sc = c.sag_compensation
    _positive("controller.sag_compensation.time_constant_s", sc.time_constant_s)
    if not 0.0 <= sc.gain <= 1.0:
        raise ScenarioError(f"controller.sag_compensation.gain must be in [0, 1] (got "
                            f"{sc.gain})")
    if sc.enabled and s.robot_variant != "series_elastic":
        raise ScenarioError(
            f"controller.sag_compensation.enabled must be false for robot_variant "
            f"{s.robot_variant!r}, which has no springs to sag")
    nyquist = 0.5 / c.period_s
    if not 0 < c.filter_cutoff_hz < nyquist:
        raise ScenarioError(
            f"controller.filter_cutoff_hz must be in (0, {nyquist:g}) Hz, below the Nyquist "
            f"frequency of the controller period (got {c.filter_cutoff_hz})"
        )
    if len(c.cop_region) != 4:
        raise ScenarioError("controller.cop_region must be [x-, x+, y-, y+] in m")
    xm, xp, ym, yp = c.cop_region
    if not (POLYGON_X[0] < xm < xp < POLYGON_X[1] and POLYGON_Y[0] < ym < yp < POLYGON_Y[1]):
        raise ScenarioError(
            f"controller.cop_region must satisfy {POLYGON_X[0]} < x- < x+ < {POLYGON_X[1]} and "
            f"{POLYGON_Y[0]} < y- < y+ < {POLYGON_Y[1]} m, inside the support polygon "
            f"(got {c.cop_region})"
        )

    for i, f in enumerate(s.faults):
        prefix = f"faults[{i}]"
        _choice(f"{prefix}.signal", f.signal, tuple(FAULT_SIGNALS))
        _choice(f"{prefix}.kind", f.kind, FAULT_KINDS)
        if f.signal == "deflection" and not c.sag_compensation.enabled:
            raise ScenarioError(
                f"{prefix}.signal 'deflection' needs controller.sag_compensation.enabled = "
                f"true: only the spring-sag compensation reads it (got it disabled)"
            )
        if not 0 <= f.start_s < s.duration_s:
            raise ScenarioError(
                f"{prefix}.start_s must be in [0, duration_s = {s.duration_s:g}) s (got "
                f"{f.start_s})"
            )
        _positive(f"{prefix}.duration_s", f.duration_s)
        if f.kind == "noise":
            _non_negative(f"{prefix}.magnitude", f.magnitude)
        size = FAULT_SIGNALS[f.signal]
        for j, k in enumerate(f.components):
            if not 0 <= k < size:
                raise ScenarioError(
                    f"{prefix}.components[{j}] must be an index in [0, {size - 1}] of "
                    f"{f.signal} (got {k})"
                )
        if f.seed is not None and f.seed < 0:
            raise ScenarioError(f"{prefix}.seed must be >= 0 (got {f.seed})")
