"""
The simulated robot behind a Nucleo: held by the claw until the first torques act.

The Nucleo emulator (hardware/emulator.py) drives it one cycle at a time with the torques
the firmware applies, and `rerun.replay_acted` drives it again offline with the torques a
bridge log says acted, so that the two are the same code. It is the profile's robot, with
two differences from the simulated plant of a run over the graph:

- the claw holds the robot at the scenario's initial pose until the firmware first enables
  the actuators (the graph's first answers take tens of ms while its endpoints warm up,
  and a robot released before them would start to fall unheld);
- the actuators' modelled delay and late answers are left out (`actuators.delay_samples`
  0, `actuators.late_share` 0): the delay of a run through the Nucleo is the link's and
  the firmware's own (PROTOCOL.md: each command acts a fixed number of cycles after its
  sample, or later when it came late).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .loop import PlantStage
from .scenario import Scenario


class HeldRobot:
    """The true chain and actuators of one robot; `cycle` advances one sample period."""

    def __init__(self, scenario: Scenario):
        robot = scenario.with_overrides({'actuators.delay_samples': 0,
                                         'actuators.late_share': 0.0})
        self.actuators = robot.make_actuators()
        self.stage = PlantStage(robot.plant_model, robot.sample_period,
                                robot.params['timing.substeps'], [robot.initial_q])
        self.actuated = robot.model.n - 1
        self.cycles = 0          # cycles since the claw opened
        self.released = False

    @property
    def q(self) -> np.ndarray:
        """Return the true angles (n,) rad now, where the sensors read them."""
        return self.stage.q[0]

    @property
    def dq(self) -> np.ndarray:
        """Return the true rates (n,) rad/s now."""
        return self.stage.dq[0]

    def cycle(self, torque: Optional[np.ndarray]) -> None:
        """
        One cycle with these torques (n-1,) N·m acting, or None: actuators disabled.

        Until the first enabled cycle the claw holds the robot and nothing moves; after it,
        a disabled cycle applies zero torque.
        """
        self.released = self.released or torque is not None
        if not self.released:
            return
        acting = np.zeros((1, self.actuated)) if torque is None \
            else np.asarray(torque, dtype=float).reshape(1, self.actuated)
        self.stage.advance(self.actuators.apply(self.cycles, acting))
        self.cycles += 1
