"""
The cascade of the paper (Section 3.2): balancer first, then feedback linearization.

The balancer gives the knee torque Γ2 first, it is limited, and only then does the partial
feedback linearization of links 3..n use the applied τ12 = (0, Γ2) to compute Γ3..Γn
(eq. 10).
"""
from __future__ import annotations

import numpy as np

from ..dynamics.linearization import LegLinearization
from .leg_reference import LegReference
from .pfl import PartialFeedbackLinearization


class CascadeController:
    """
    Balancer for the knee, then feedback linearization for links 3..n.

    torque_limits: (Γ2max, ..., Γnmax) in N·m, symmetric. trajectory: the reference of
    links 3..n (a PiecewiseBezier; the controller node replaces it at run time).
    knee_dither: None, or dither(t) -> a torque (N·m) added to the balancer's knee torque,
    a known excitation independent of the state for identifying the robot: a knee torque
    that is all feedback of the state biases the fit (core/ident/identification.py).
    """

    def __init__(self, linearization: LegLinearization, reference: LegReference, balancer,
                 pfl: PartialFeedbackLinearization, torque_limits, trajectory,
                 knee_dither=None):
        self.linearization = linearization
        self.reference = reference
        self.balancer = balancer
        self.pfl = pfl
        self.torque_limits = np.asarray(torque_limits, dtype=float)
        self.trajectory = trajectory
        self.knee_dither = knee_dither

    @property
    def mode(self) -> str:
        return self.balancer.mode

    def reset(self, runs: int) -> None:
        self.balancer.reset(runs)
        self.pfl.reset(runs)

    @property
    def state(self) -> np.ndarray:
        """Return the internal state per run: the balancer's, then the tracking integrators."""
        return np.column_stack((self.balancer.state, self.pfl.state))

    @state.setter
    def state(self, value) -> None:
        width = self.balancer.state.shape[1]
        self.balancer.state = value[:, :width]
        self.pfl.state = value[:, width:]

    def torques(self, t: float, q, dq, effort_knee, estimate):
        """
        (commanded, limited, derivatives) for a batch of measured states at sample time t (s).

        q, dq: (runs, n); effort_knee: knee torque applied over the previous period (runs,);
        estimate: the GPI observer's (runs, 5) or None. commanded: Γ2..Γn demanded (the
        knee's before its limit; Γ3..Γn computed with the limited knee torque); limited:
        the same after the limits (what the plant may apply); derivatives: the reference of
        links 3..n at t, orders 0..4 (rad/s^k).
        """
        derivatives = self.trajectory.derivatives(t)
        # the leg's target at t (7 µs a sample), for the balancers that use it
        target = self.reference.target(derivatives) if self.balancer.uses_target else None
        knee = self.balancer.knee_torque(t, q, dq, effort_knee, estimate, target,
                                         self.trajectory)
        if self.knee_dither is not None:
            knee = knee + self.knee_dither(t)
        commanded, limited = self.pfl.track(q, dq, knee, derivatives[:3], self.torque_limits)
        self.balancer.commit(limited[:, 0])
        return commanded, limited, derivatives
