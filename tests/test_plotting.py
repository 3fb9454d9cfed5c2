"""The figures (``slopebal_drake.plotting``) on synthetic logs: what they draw follows from the
logs by the rules their docstrings state."""

from __future__ import annotations

import numpy as np

from slopebal_drake import plotting


def _legend_labels(ax) -> set[str]:
    return {text.get_text() for text in ax.get_legend().get_texts()}


def _impact_log(n: int = 400) -> dict:
    t = np.linspace(0.0, 2.0, n)
    f_z = np.full(n, 300.0)
    f_z[0] = 0.0  # the sampled F/T port before the plant's first step
    f_z[-40:] = -14.0  # the feet unloaded: a fall
    cop = np.vstack([0.01 * np.sin(t), np.zeros(n)])
    cop[0, -40:] = -1.16  # -tau_y / f_z with f_z near zero
    return {"t": t, "f_z": f_z[None, :], "p_cop": cop, "gate": np.ones((1, n)),
            "alpha_foot": np.zeros((2, n)), "alpha_est": np.zeros((2, n)),
            "board_angles": np.zeros((2, n))}


def test_fig8_draws_the_cop_only_while_the_feet_are_loaded():
    log = _impact_log()
    fig = plotting.fig8_impact({"always_update": log}, t_impact=1.0, name="experiment_I_slow")
    ax = fig.axes[1]
    x_line = next(line for line in ax.get_lines() if line.get_label() == r"$x_{cop}$ (F/T)")
    y = np.asarray(x_line.get_ydata(), float)
    loaded = log["f_z"][0] >= 0.1 * 300.0
    assert np.all(np.isnan(y[~loaded])) and np.allclose(y[loaded], log["p_cop"][0][loaded])
    assert ax.get_ylim()[0] > -0.2  # the axis is the polygon's scale, not the fall's metres
    assert {"firm region, x", "support polygon, x"} <= _legend_labels(ax)
    assert "strike" in _legend_labels(fig.axes[0])
    assert fig.get_suptitle().startswith("experiment_I_slow:")


def test_fig10_shades_where_the_gate_held_the_estimate_and_marks_the_window():
    n = 200
    t = np.linspace(0.0, 4.0, n)
    gate = np.ones(n)
    gate[(t > 2.0) & (t < 2.2)] = 0.0
    log = {"t": t, "gate": gate[None, :], "board_angles": np.zeros((2, n)),
           "alpha_filter": np.zeros((2, n)), "alpha_filter_dot": np.zeros((2, n))}
    fig = plotting.fig10_inclination(log, t_start=2.4, name="experiment_II")
    assert ({"estimate held (gate closed)", "metrics from here (after the ramp-in)"}
            <= _legend_labels(fig.axes[0]))
    assert fig.get_suptitle().startswith("experiment_II:")
    dt = t[1] - t[0]
    closed = t[gate < 0.5]
    for ax in fig.axes:
        # the shading spans the held samples (to half a sample either side: step="mid")
        (shade,) = ax.collections
        x = np.concatenate([path.vertices[:, 0] for path in shade.get_paths()])
        assert closed[0] - dt <= x.min() <= closed[0] and closed[-1] <= x.max() <= closed[-1] + dt
        # and the window's start is a dashed vertical line at t_start on both axes
        (marker,) = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
        assert list(marker.get_xdata()) == [2.4, 2.4]


def _attitude_log(n: int = 100) -> dict:
    t = np.linspace(0.0, 3.0, n)
    return {"t": t, "p_cop": np.zeros((2, n)), "p_cop_true": np.zeros((2, n)),
            "pelvis_rpy": np.zeros((3, n))}


def test_fig11_shades_the_papers_experiment_II_ranges_where_asked():
    fig = plotting.fig11_cop_attitude(_attitude_log(), name="experiment_II")
    assert "paper's range (Exp. II)" in _legend_labels(fig.axes[0])
    assert "paper's pitch range (Exp. II)" in _legend_labels(fig.axes[1])
    for ax, (lo, hi) in zip(fig.axes, [(-0.04, 0.11), (-7.0, 3.0)], strict=True):
        (band,) = ax.patches  # the paper's Sec. III numbers, in m and deg
        y = band.get_transform().transform(band.get_path().vertices)[:, 1]
        y = ax.transData.inverted().transform(np.column_stack([np.zeros_like(y), y]))[:, 1]
        assert np.isclose(y.min(), lo) and np.isclose(y.max(), hi), (y.min(), y.max())
    assert fig.get_suptitle().startswith("experiment_II:")


def test_fig11_without_ranges_draws_no_band():
    # The paper gives COP and attitude ranges for Experiment II only: the surfboard's Fig. 11
    # must not show them as if they were its own.
    fig = plotting.fig11_cop_attitude(_attitude_log(), paper_cop=None, paper_pitch=None,
                                      name="experiment_III")
    for ax in fig.axes:
        assert not any("paper" in label for label in _legend_labels(ax))
        assert not ax.patches  # axhspan adds a patch
    assert fig.get_suptitle().startswith("experiment_III:")


def _hlines(ax) -> list[float]:
    """The heights of the axis's horizontal lines (axhline: constant y over axes x 0..1)."""
    return [float(line.get_ydata()[0]) for line in ax.get_lines()
            if list(line.get_xdata()) == [0, 1]]


def test_fig8_draws_the_region_it_is_given_and_the_support_polygon():
    # A run with its own controller.cop_region must see that region, not the paper's.
    region = (-0.02, 0.05, -0.09, 0.09)
    fig = plotting.fig8_impact({"logic": _impact_log()}, region=region)
    lines = _hlines(fig.axes[1])
    # the firm region's x bounds, and the sole's heel and toe edges (0.06 m behind and 0.13 m
    # ahead of the ankle: the 0.19 m foot of the data sheet)
    for y in (-0.02, 0.05, -0.06, 0.13):
        assert np.isclose(lines, y).sum() == 1, (y, lines)
    assert not np.isclose(lines, -0.03).any() and not np.isclose(lines, 0.10).any()


def _pushed_log(direction_sign: float, n: int = 400) -> dict:
    """An impact log with a 0.1 s push of 6 N toward ``direction_sign`` x (bob_push in W)."""
    log = _impact_log(n)
    t = log["t"]
    f_x = np.where((t > 1.0) & (t < 1.1), 6.0 * direction_sign, 0.0)
    impulse = np.cumsum(f_x) * (t[1] - t[0])
    log["bob_push"] = np.vstack([f_x, impulse, np.zeros(n), np.zeros(n)])
    return log


def test_fig8_draws_the_bobs_push_along_its_direction_for_a_strike_from_either_side():
    # From the front the bob pushes toward -x, from behind toward +x: both traces must rise
    # from 0 to the push's 6 N and 0.6 N s (0.1 s), not be clipped flat for the back strike.
    for direction, sign in (("front", -1.0), ("back", 1.0)):
        fig = plotting.fig8_impact({"logic": _pushed_log(sign)}, direction=direction)
        ax = fig.axes[2]
        toward = "-x" if direction == "front" else "+x"
        (impulse,) = [line for line in ax.get_lines()
                      if line.get_label() == f"impulse on the robot, {toward} [N s]"]
        (force,) = [line for a in fig.axes for line in a.get_lines()
                    if line.get_label() == f"bob's force, {toward} [N] (clipped at 10)"]
        assert np.isclose(np.max(impulse.get_ydata()), 0.6, rtol=0.05), direction
        assert np.isclose(np.max(force.get_ydata()), 6.0), direction
        assert np.min(impulse.get_ydata()) >= -1e-12, direction


def test_the_surfboard_figure_is_headed_by_its_scenario():
    n = 50
    log = {"t": np.linspace(0.0, 1.0, n), "board_angles": np.zeros((2, n)),
           "alpha_filter": np.zeros((2, n)), "pelvis_rpy": np.zeros((3, n)),
           "bottle_tilt": np.zeros((1, n))}
    fig = plotting.fig_surfboard(log, name="my_surfboard")
    assert fig.get_suptitle().startswith("my_surfboard:")
