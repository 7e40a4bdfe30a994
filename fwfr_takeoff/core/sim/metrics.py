"""The fall rule and the summary figures of a run: one definition for every run and log."""
from __future__ import annotations

import numpy as np

from ..dynamics.linearization import balanced_knee_angles


def fallen(q, q0, threshold: float) -> np.ndarray:
    """Tell where |θ1 - θ10| > threshold (rad) or the state is not finite: the robot fell."""
    return ~(np.abs(np.asarray(q)[..., 0] - q0[0]) <= threshold)


def has_fallen(q, q0, threshold: float) -> bool:
    """`fallen` for one state q (n,) rad, in Python floats: a node's check of every sample."""
    return not abs(float(q[0]) - float(q0[0])) <= threshold


def balanced_posture(scenario, reference) -> np.ndarray:
    """
    Return (θ1, θ2) (rad, (..., 2)) of the leg at rest under the actuated links' reference.

    θ1 = θ10 and θ2 the knee angle that balances the plant on its passive joint for that
    posture of links 3..n, solved on the nonlinear chain (`balanced_knee_angles`) from the
    leg reference's linearized balance at q0 (for the inverted 20° hip move the two differ
    enough to change a tip error by half).
    """
    reference = np.asarray(reference, dtype=float)
    linear = scenario.leg_reference.balanced_posture(reference)
    theta2 = balanced_knee_angles(scenario.plant_model, float(scenario.q0[0]), reference,
                                  linear[..., 1])
    return np.stack((linear[..., 0], theta2), axis=-1)


def tip_error(scenario, q, reference, balanced: bool = True) -> np.ndarray:
    """
    Return the distance (m) of the true tip from where it would be at the desired posture.

    Per sample: the tracking error controllers are compared by. The desired posture is the
    reference q*3..n of the actuated links with the leg at rest under it: balanced, θ1 =
    θ10 and θ2 the knee angle that balances that hip posture on the plant
    (`balanced_posture`); else the leg at the operating point (θ10, θ20).
    """
    plant = scenario.plant_model
    reference = np.asarray(reference, dtype=float)
    leg = (balanced_posture(scenario, reference) if balanced
           else np.broadcast_to(scenario.q0[:2], reference.shape[:-1] + (2,)))
    desired = np.concatenate((leg, reference), axis=-1)
    return np.linalg.norm(plant.tip_position(q) - plant.tip_position(desired), axis=-1)


def run_metrics(scenario, series: dict, mode: str) -> dict:
    """
    Summary figures of one run from its time series (keys as in RunRecord).

    series['q'] is the true state where it is known (simulation; the sim plant's true-state
    topic in a log), otherwise the measured one; series['state_source'] says which.
    tip_error_rms_mm (`tip_error` from the balanced posture) is the tracking error this
    project compares controllers by, because the paper's objective is the tip's trajectory
    and the feedback-linearized joints alone track almost identically under every leg
    controller; tip_error_operating_point_rms_mm is the same from (θ10, θ20, q*), where
    the leg is not at rest once the hip has moved.
    peak_torque_Nm is the largest torque that acted (the effort), saturation_time_s the
    time the controller demanded more than the limits. A run that ends early without
    falling (a log cut short) is `complete: false` and is judged on what it holds.
    """
    q = series['q']
    q0 = scenario.q0
    limits = scenario.torque_limits
    tip = tip_error(scenario, q, series['reference'])
    tracking = np.degrees(np.sqrt(np.mean((q[:, 2:] - series['reference']) ** 2, axis=0)))
    commanded = series['commanded']
    excursion = float(np.degrees(np.max(np.abs(q[:, 0] - q0[0]))))
    balanced = balanced_posture(scenario, series['reference'])
    leg_error = np.degrees(np.sqrt(np.mean(np.sum((q[:, :2] - balanced) ** 2, axis=1))))
    fell = bool(np.any(fallen(q, q0, scenario.fall_threshold)))
    # complete: it reaches the end of the run (over a serial link some frames may be lost
    # on the way; `samples` says how many it holds)
    complete = series['stamps_ns'][-1] >= scenario.steps * scenario.sample_period_ns
    applied = series['effort'][:, 1:]   # what acted on the links over each period
    return {
        'scenario': scenario.name,
        'mode': mode,
        'state_source': series.get('state_source', 'true'),
        'duration_s': float(series['stamps_ns'][-1] / 1e9),
        'samples': int(len(q)),
        'complete': bool(complete),
        'fell': fell,
        'upright': bool(complete and not fell),
        'max_passive_excursion_deg': excursion,
        'max_knee_excursion_deg': float(np.degrees(np.max(np.abs(q[:, 1] - q0[1])))),
        'leg_error_rms_deg': float(leg_error),
        'tracking_rms_deg': tracking.tolist(),
        'tip_error_rms_mm': float(1e3 * np.sqrt(np.mean(tip ** 2))),
        'tip_error_operating_point_rms_mm': float(1e3 * np.sqrt(np.mean(tip_error(
            scenario, q, series['reference'], balanced=False) ** 2))),
        'peak_torque_Nm': np.max(np.abs(applied), axis=0).tolist(),
        'saturation_time_s': (np.sum(np.abs(commanded) > limits, axis=0)
                              * scenario.sample_period).tolist(),
    }
