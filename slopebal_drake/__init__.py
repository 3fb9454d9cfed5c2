"""slopebal_drake: humanoid balance on changing slopes, as a Drake systems diagram.

Implements Li, Tsagarakis and Caldwell, "Stabilizing Humanoids on Slopes Using Terrain
Inclination Estimation" (COMAN, IIT): passivity-based admittance control from foot F/T sensing,
plus logic-based (COP-gated) terrain inclination estimation, on a COMAN-like compliant humanoid
standing on an actuated tilting board.
"""

__version__ = "0.1.0"
