"""The torque limit: one rule for the controller, the plant, the bridge and the logs."""
from __future__ import annotations

import numpy as np


def saturate(torque, limits):
    """Clip torques Γ (N·m, shape (..., m)) to the symmetric limits (N·m, shape (m,))."""
    return np.minimum(np.maximum(torque, -limits), limits)
