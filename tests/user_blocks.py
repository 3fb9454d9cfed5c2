"""Controller blocks a user might write, for the swap-a-block tests (``test_controller.py``
imports them; ``test_cli.py`` loads this file by path, as ``slopebal run --replace`` would)."""

from pydrake.systems.framework import LeafSystem


class GateOpenEstimator(LeafSystem):
    """A user's estimator: the foot inclination taken as the terrain's, always (no logic)."""

    def __init__(self, alpha_est_size=2, gate=True):
        super().__init__()
        foot = self.DeclareVectorInputPort("alpha_foot_in", 2)
        self.DeclareVectorOutputPort("alpha_est", alpha_est_size,
                                     lambda c, o: o.SetFromVector(foot.Eval(c)[:alpha_est_size]))
        self.DeclareVectorOutputPort("alpha_foot", 2,
                                     lambda c, o: o.SetFromVector(foot.Eval(c)))
        if gate:
            self.DeclareVectorOutputPort("gate", 1, lambda c, o: o.SetAtIndex(0, 1.0))


def without_gate():
    """The same estimator missing the ``gate`` output the loop logs: breaks the contract."""
    return GateOpenEstimator(gate=False)


class ReadsAnUnknownSignal(GateOpenEstimator):
    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("board_angle", 2)  # ground truth: not a controller signal
