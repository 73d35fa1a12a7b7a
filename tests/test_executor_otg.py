"""The stop-safety primitive: exact extent of the fastest jerk-limited stop (otg.ArmOTG)."""
from __future__ import annotations

import numpy as np
import ruckig

from robot.executor import ArmLimits
from robot.executor.otg import ArmOTG


def _sampled_extent(otg: ArmOTG, p, v, a, n=4000):
    inp = ruckig.InputParameter(7)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.synchronization = ruckig.Synchronization.No
    inp.max_velocity = otg.limits.velocity.tolist()
    inp.max_acceleration = otg.limits.acceleration.tolist()
    inp.max_jerk = otg.limits.jerk.tolist()
    inp.current_position, inp.current_velocity, inp.current_acceleration = p.tolist(), v.tolist(), a.tolist()
    inp.target_velocity, inp.target_acceleration = [0.0] * 7, [0.0] * 7
    traj = ruckig.Trajectory(7)
    ruckig.Ruckig(7).calculate(inp, traj)
    xs = np.array([traj.at_time(t)[0] for t in np.linspace(0, traj.duration, n)])
    return xs.min(axis=0), xs.max(axis=0)


def test_stop_extent_matches_the_sampled_stop_including_turning_points():
    lim = ArmLimits.piper()
    otg = ArmOTG(lim)
    rng = np.random.default_rng(0)
    turned = 0
    for _ in range(150):
        p = rng.uniform(-1, 1, 7)
        v = rng.uniform(-1, 1, 7) * lim.velocity * rng.choice([1.0, 0.05])  # also small velocities
        a = rng.uniform(-1, 1, 7) * lim.acceleration
        lo, hi = otg.stop_extent(p, v, a)
        slo, shi = _sampled_extent(otg, p, v, a)
        assert np.all(slo >= lo - 1e-9) and np.all(shi <= hi + 1e-9)  # never underestimates
        step = lim.velocity * 0.3 / 4000  # sampling resolution of the reference
        assert np.all(lo >= slo - step) and np.all(hi <= shi + step)  # and is tight
        turned += int(np.sum((v * a < 0) & (np.abs(v) < a * a / (2 * lim.jerk))))
    assert turned > 20  # the turning-point branch was exercised


def test_brake_from_a_stop_safe_state_stays_inside_and_comes_to_rest():
    lim = ArmLimits.piper()
    otg = ArmOTG(lim)
    otg.p = lim.upper - np.append(np.full(6, 0.3), 0.03)
    otg.v = lim.velocity * 0.8
    otg.a = np.zeros(7)
    lo, hi = otg.stop_extent(otg.p, otg.v, otg.a)
    assert np.all(hi <= lim.upper)
    for _ in range(200):
        otg.brake(0.005)
        assert np.all(otg.p <= hi + 1e-12) and np.all(otg.p >= lim.lower)
    assert otg.at_rest
