"""The sagittal sway on a constant slope: the linear model's mode against the simulation.

``python tools/slope_sway.py [--slope DEG] [--tau-c S] [--duration S]`` ramps the board of
``flat_balance`` to a constant pitch (4 deg/s from 1 s), with the spring-sag compensation at
time constant ``--tau-c`` (0: off), and measures the robot's sway there two ways:

- linearised (``analysis.full_robot``) at the sloped equilibrium: the board's ramp and the
  sag's low-pass settle under raised joint damping, which does not move the equilibrium, then
  0.05 s with the model's damping (:func:`~slopebal_drake.analysis.full_robot.settle` with a
  short ``free_s``: an unstable sway must not grow before the finite differences); the
  slowest oscillatory modes are printed with their growth rates;
- with ``--slopes 14,16,...``: linearised only, one line per slope, the sagittal sway (the
  least damped mode between 0.3 and 1.5 Hz) with and without the compensation;
- with ``--slopes 14,16,... --margins``: the loop margins per slope instead (the experiments'
  gains, no compensation; the loop broken at the admittance's torque input): gain and delay
  margins per axis and the first unstable added delay;
- simulated from the start for ``--duration`` s: the pelvis pitch's standard deviation and the
  F/T COP's range in 4 s windows from the ramp's end, and the rate at which the sway's
  amplitude grows or decays while the COP stays off the sole's edges (the linear regime).

The ``envelope_sag`` study found that with the compensation at its defaults the robot falls
from the 24 and 28 deg constant slopes it holds without it (docs/studies.md); this tool is
the analysis behind that paragraph of docs/stability.md.
"""

import argparse
import math
import sys

import numpy as np

from slopebal_drake.analysis import full_robot as fr
from slopebal_drake.diagram import build_diagram
from slopebal_drake.robot.model import FOOT_HEEL, FOOT_TOE
from slopebal_drake.run import simulate

EDGE = 0.005  # [m]: a COP within this of the sole's heel or toe edge is not linear any more


def setup_for(slope_deg: float, tau_c: float) -> fr.FullRobotSetup:
    sag = (("controller.sag_compensation.enabled", 1),
           ("controller.sag_compensation.time_constant_s", tau_c)) if tau_c > 0 else ()
    return fr.ramped_slope_setup(slope_deg, sag)


def linear_sway(setup: fr.FullRobotSetup) -> tuple[fr.FullRobotLinearization, list[dict]]:
    lin = fr.linearize_ramped_slope(setup)
    return lin, fr.oscillatory_modes(lin.closed)


def simulated_sway(setup: fr.FullRobotSetup, duration: float) -> dict:
    s = fr.analysis_scenario(setup)
    s.duration_s = duration
    r = simulate(build_diagram(s), duration, progress=False)
    t, pitch, cop = r.logs["t"], r.logs["pelvis_rpy"][1], r.logs["p_cop"][0]
    ramp_end = fr.board_still_from(s)
    windows = []
    for a in np.arange(ramp_end + 1.0, t[-1] - 3.999, 4.0):
        w = (t >= a) & (t < a + 4.0)
        windows.append({"start_s": float(a), "pitch_std_deg": math.degrees(np.std(pitch[w])),
                        "cop_min_m": float(cop[w].min()), "cop_max_m": float(cop[w].max())})
    linear = []
    for win in windows:
        if win["cop_min_m"] < -FOOT_HEEL + EDGE or win["cop_max_m"] > FOOT_TOE - EDGE:
            break
        linear.append(win)
    rate = None
    if len(linear) >= 2:
        rate = float(np.polyfit([w["start_s"] for w in linear],
                                np.log([w["pitch_std_deg"] for w in linear]), 1)[0])
    return {"fell": r.fell, "fall_time_s": r.fall_time_s, "windows": windows,
            "linear_windows": len(linear), "rate_per_s": rate}


def sway_table(slopes, tau_c: float, free_s: float) -> None:
    """Print the linear sway mode per slope, without and with the compensation, linearised
    after ``free_s`` of settling with the model's own damping."""
    print("slope [deg] | without: Hz, damping ratio, 1/s | "
          f"tau_c {tau_c:g} s: Hz, damping ratio, 1/s")
    for slope in slopes:
        cells = []
        for tc in (0.0, tau_c):
            try:
                lin = fr.linearize_ramped_slope(setup_for(slope, tc), free_s=free_s,
                                                open_loop=False)
                sway = fr.oscillatory_modes(lin.closed, min_hz=0.3, max_hz=1.5, count=1)[0]
                cells.append(f"{sway['frequency_hz']:.3f}, {sway['damping_ratio']:+.3f}, "
                             f"{sway['rate_per_s']:+.3f}")
            except (fr.LinearizationError, fr.NeutralModeError) as e:
                cells.append(f"not linearised ({type(e).__name__})")
        print(f"{slope:g} | " + " | ".join(cells))


def margins_table(slopes, free_s: float) -> None:
    """Print the loop margins per slope (no compensation), linearised after ``free_s`` of
    settling with the model's own damping: gain margin [dB], delay margin [ms] and its
    crossover [rad/s], first unstable added delay [periods], per axis."""
    print("slope [deg] | F/T COP [cm] | max |z| | "
          + " | ".join(f"{axis}: GM dB, DM ms (at rad/s), first unstable delay"
                       for axis in fr.AXES))
    for slope in slopes:
        try:
            lin = fr.linearize_ramped_slope(setup_for(slope, 0.0), free_s=free_s)
        except (fr.LinearizationError, fr.NeutralModeError) as e:
            print(f"{slope:g} | not linearised ({type(e).__name__})")
            continue
        rho = lin.closed.max_abs_eig()
        red, swap = lin.open.reduced(), fr.GainSwap(lin.closed)
        cells = []
        for axis in fr.AXES:
            m = fr.loop_margins(fr.axis_loop_transfer(red, axis), max_abs_eig=rho).margins
            cells.append(f"{m.gain_margin_db:.2f}, {m.delay_margin_ms:.1f} "
                         f"({m.delay_crossover_rad_s:.0f}), "
                         f"{fr.first_unstable_delay(swap, axis)}")
        print(f"{slope:g} | {100 * lin.equilibrium.p_cop[0]:+.2f} | {rho:.7f} | "
              + " | ".join(cells), flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slope", type=float, default=24.0, help="board pitch [deg] (24)")
    parser.add_argument("--tau-c", type=float, default=1.0,
                        help="sag compensation's time constant [s], 0: off (1)")
    parser.add_argument("--duration", type=float, default=30.0,
                        help="simulated seconds (30)")
    parser.add_argument("--slopes", default=None,
                        help="comma-separated board pitches [deg]: the linear sway only")
    parser.add_argument("--margins", action="store_true",
                        help="with --slopes: the loop margins per slope instead of the sway")
    parser.add_argument("--free-s", type=float, default=0.05,
                        help="with --slopes: settling with the model's own damping before "
                             "the linearisation [s] (0.05)")
    args = parser.parse_args(argv)
    if not args.free_s >= 0.0:
        parser.error(f"--free-s must be >= 0 s (got {args.free_s:g})")
    if args.slopes is not None:
        try:
            slopes = [float(v) for v in args.slopes.split(",")]
        except ValueError:
            parser.error(f"--slopes must be numbers separated by commas (got {args.slopes!r})")
        if args.margins:
            margins_table(slopes, args.free_s)
        else:
            sway_table(slopes, args.tau_c if args.tau_c > 0 else 1.0, args.free_s)
        return 0
    if args.margins:
        parser.error("--margins needs --slopes")
    setup = setup_for(args.slope, args.tau_c)
    lin, modes = linear_sway(setup)
    eq = lin.equilibrium
    print(f"slope {args.slope:g} deg, sag compensation "
          f"{'off' if args.tau_c <= 0 else f'tau_c {args.tau_c:g} s'}: equilibrium at "
          f"t = {eq.time:.1f} s, F/T COP {100 * eq.p_cop[0]:+.2f} cm, "
          f"max |z| {lin.closed.max_abs_eig():.7f}")
    for mode in modes:
        print(f"  linear: {mode['frequency_hz']:.3f} Hz, |z| {mode['abs']:.7f}, "
              f"{mode['rate_per_s']:+.3f} 1/s (damping ratio {mode['damping_ratio']:+.4f})")
    sim = simulated_sway(setup, args.duration)
    print(f"  simulated {args.duration:g} s: "
          + (f"fell at {sim['fall_time_s']:.2f} s" if sim["fell"] else "stood"))
    for w in sim["windows"]:
        print(f"    {w['start_s']:5.1f}-{w['start_s'] + 4:.1f} s: pelvis pitch std "
              f"{w['pitch_std_deg']:.2f} deg, COP ({100 * w['cop_min_m']:+.1f}, "
              f"{100 * w['cop_max_m']:+.1f}) cm")
    if sim["rate_per_s"] is not None:
        print(f"  simulated sway amplitude: {sim['rate_per_s']:+.3f} 1/s over the first "
              f"{sim['linear_windows']} windows (COP off the sole's edges)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
