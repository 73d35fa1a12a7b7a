"""Rolling ball: one frame carries no velocity, the ball keeps rolling, and only a catch in time counts."""
import math

import numpy as np
import pytest

import sim
from sim.tasks import rolling_ball as R


@pytest.fixture(scope="module")
def env():
    e = sim.make("rolling_ball", seed=0, image_size=64)
    yield e
    e.close()


def test_one_frame_shows_the_position_but_not_the_velocity(env):
    """The design rule of notes/tasks.md: the decision-time frame must not reveal the hidden variable.
    Put the ball at one place with two opposite-side headings and different spins: every camera renders
    the same pixels, so only a second frame can tell where it goes."""
    import mujoco

    env.reset(seed=3)
    pos = [0.45, 0.05, R.RADIUS]
    adr = env.sim.model.joint("ball_free").qposadr[0]
    frames = []
    for heading, speed, turn in ((math.pi - 0.4, 0.2, 0.3), (math.pi + 0.4, 0.3, 2.1)):
        env._launch(np.array(pos[:2]), heading, speed)
        env.sim.data.qpos[adr + 3: adr + 7] = [math.cos(turn / 2), 0.6 * math.sin(turn / 2), 0.8 * math.sin(turn / 2), 0]
        mujoco.mj_forward(env.sim.model, env.sim.data)
        frames.append(env.observation().images)
        assert np.allclose(env.sim.data.xpos[env.sim.model.body("ball_seen").id], pos)
    for cam in frames[0]:
        np.testing.assert_array_equal(frames[0][cam], frames[1][cam], err_msg=cam)
    # ... while the two launches cross the catch line far apart (what the arm must know)
    crosses = []
    for heading in (math.pi - 0.4, math.pi + 0.4):
        env._launch(np.array(pos[:2]), heading, 0.25)
        crosses.append(env.cross_pos[1])
    assert abs(crosses[0] - crosses[1]) > 0.1


def test_the_ball_keeps_rolling_and_the_heading_is_spread(env):
    """The ball's friction wins over the table's (priority): it slows by well under 0.1 m/s^2 and crosses
    the catch line on every seed, at lateral positions spread over the table."""
    cross_y = []
    for seed in range(12):
        env.reset(seed=seed)
        assert R.MIN_CROSS_TIME <= env.cross_time < env.episode_seconds - 0.3
        assert abs(env.cross_pos[0] - R.CATCH_X) < 0.01
        cross_y.append(env.cross_pos[1])
        start_speed = env.launch["speed"]
        for _ in range(15):  # 0.5 s with the arms holding
            env.advance(env.sim.joint_state())
        vel = env.sim.data.qvel[env.sim.model.joint("ball_free").dofadr[0]:][:2]
        assert start_speed - np.linalg.norm(vel) < 0.05
        m, d = env.sim.model, env.sim.data
        assert np.linalg.norm(d.xpos[m.body("ball_seen").id] - d.xpos[m.body("ball").id]) < 1e-3  # drawn where it is
    assert np.ptp(cross_y) > 0.25
    assert _orange_pixels(env.observation().images["front"]) >= 4  # the orange ball is drawn


def test_a_catch_after_the_end_line_does_not_count(env):
    """Holding still fails; the expert catches; a gripper parked just behind the end line, where the ball
    rolls into it, still fails (it came too late)."""
    env.reset(seed=1)
    ex = env.expert()
    while not env.done:
        env.advance(ex.act(env.privileged(), 1)[0])
    out = env.outcome()
    assert env.success() and out["closest_cm"] < R.CATCH_RADIUS * 100
    # where the expert's gripper was when it caught the ball: on the crossing point, low
    assert abs(out["arm_y_cm"] - out["cross_y_cm"]) < 2.0 and 0.0 < out["arm_height_cm"] < 3.0

    from sim import experts as E
    env.reset(seed=1)
    arm = E.arm_for(env.cross_pos[1])
    late_x = R.END_X - 0.05
    y_at_late = env.cross_pos[1] + (env.cross_pos[1] - env.launch["start"][1]) / (env.launch["start"][0] - R.CATCH_X) * (R.CATCH_X - late_x)
    q0 = E.ready_q14()
    park = E.across_grasp(arm, [late_x, y_at_late, R.CATCH_HEIGHT], [0.0, 1.0], q0[E.arm_slice(arm)][:6])
    target = E.with_arm(q0, arm, park, E.OPEN)
    while not env.done:
        env.advance(target)
    assert not env.success()
    out = env.outcome()
    assert out["closest_cm"] > R.CATCH_RADIUS * 100
    # the parked gripper, measured when the ball crosses the catch line: where it was parked
    park_y = env.grasp_positions()[0 if arm == "left" else 1][1]
    assert out["arm_y_cm"] == pytest.approx(100 * park_y, abs=0.2) and out["arm_height_cm"] < 3.0


def _orange_pixels(image: np.ndarray) -> int:
    image = image.astype(int)
    return int(((image[..., 0] - image[..., 2]) > 120).sum())  # the table is brown, the arms grey


def test_hide_after_takes_the_ball_out_of_every_camera_and_changes_nothing_else():
    """``hide_after=0.5``: frames up to 0.5 s show the ball, later ones show none (in no camera), while the
    ball rolls, the expert acts and the episode ends exactly as without the option; the outcome adds how far
    sideways the ball went after its last frame."""
    seen, hidden = sim.make("rolling_ball", seed=0, image_size=64), sim.make("rolling_ball", seed=0, image_size=64, hide_after="0.5")
    try:
        with pytest.raises(ValueError, match="hide_after"):
            sim.make("rolling_ball", hide_after="-1")
        obs_s, obs_h = seen.reset(seed=4), hidden.reset(seed=4)
        experts = seen.expert(), hidden.expert()
        for step in range(seen.max_steps):
            for cam in obs_s.images:
                visible = _orange_pixels(obs_h.images[cam])
                if step == 15:
                    last_seen_y = seen.task_state()["ball"][1]
                if step <= 15:  # frame 15 is at 0.5 s
                    np.testing.assert_array_equal(obs_h.images[cam], obs_s.images[cam], err_msg=f"{cam} at frame {step}")
                else:
                    assert visible == 0, f"{cam} shows the ball at frame {step}"
            assert _orange_pixels(obs_s.images["front"]) >= 4  # the ball is in the front view all along
            np.testing.assert_array_equal(obs_h.state, obs_s.state)
            assert hidden.task_state() == seen.task_state()
            obs_s = seen.step(experts[0].act(seen.privileged(), 1)[0])
            obs_h = hidden.step(experts[1].act(hidden.privileged(), 1)[0])
        outcome = hidden.outcome()
        unseen = outcome.pop("unseen_drift_cm")
        assert hidden.success() == seen.success() and outcome == seen.outcome() and "unseen_drift_cm" not in seen.outcome()
        assert unseen == pytest.approx(abs(100 * seen.cross_pos[1] - 100 * last_seen_y), abs=0.051)
        hidden.reset(seed=4)
        assert not hidden.hidden and hidden.sim.model.geom_group[hidden._seen_geom] == 0  # the next episode shows it again
    finally:
        seen.close()
        hidden.close()
