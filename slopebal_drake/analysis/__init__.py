"""Stability analysis of the admittance loop: the reduced model of Fig. 3, its linearisation, and
gain/phase/delay margins and stability maps (python-control) for any discrete linear loop.

Modules:

- :mod:`slopebal_drake.analysis.reduced_model`: the 1-DOF compliant inverted pendulum of eq. (3)
  closed by :class:`~slopebal_drake.systems.discrete_admittance.DiscreteAdmittance`, the ideal
  virtual spring-damper of eq. (4), their simulation, and the closed-form state space.
- :mod:`slopebal_drake.analysis.linearization`: Jacobians of a diagram's one-period discrete map
  (Drake ``Linearize`` where allowed, AutoDiffXd of the whole map, or Simulator finite
  differences), for any discrete diagram.
- :mod:`slopebal_drake.analysis.margins`: margins, closed-loop eigenvalues, Bode/Nyquist/unit-circle
  figures and stability maps for a discrete open loop ``(A, B, C, D, dt)``.
"""
