"""Study specs shipped with the package (``slopebal sweep NAME``); see :mod:`slopebal_drake.sweep`.

``envelope``, ``impact_threshold`` and ``robustness`` are the full studies; each ``*_ci`` twin is
a small version of the same study for the test suite.
"""
