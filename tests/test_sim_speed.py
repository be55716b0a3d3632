"""The fast step path (``KitchenEnv.fast_step``) leaves the dynamics exactly as robosuite's stock
path: same case, same actions -> the same joint positions (and velocities) after 300 steps."""
import numpy as np
import pytest

from clo.sim.cases import make_case
from clo.sim.registry import TASKS, make_env
from clo.sim.spec import ACTION_DIM

TOL = 1e-6


def action_sequence(steps: int, seed: int = 0) -> np.ndarray:
    """Piecewise-constant random actions (new one every 15 steps) with base-mode stretches and
    gripper open/close, so the arm, base, torso and gripper controllers are all exercised."""
    rng = np.random.default_rng(seed)
    acts = []
    for _ in range(0, steps, 15):
        a = rng.uniform(-0.6, 0.6, ACTION_DIM)
        a[6] = rng.choice([-1.0, 1.0])
        a[11] = 1.0 if rng.random() < 0.3 else -1.0
        acts += [a] * 15
    return np.array(acts[:steps])


def rollout(task: str, fast: bool, steps: int) -> tuple[np.ndarray, np.ndarray]:
    env = make_env(task, make_case(task, "test", 0))
    env.fast_step = fast
    env.reset_to_case(make_case(task, "test", 0))
    for a in action_sequence(steps):
        env.step_action(a)
    return np.array(env.sim.data.qpos), np.array(env.sim.data.qvel)


def assert_same(task: str, steps: int) -> None:
    q_fast, v_fast = rollout(task, True, steps)
    q_stock, v_stock = rollout(task, False, steps)
    assert np.max(np.abs(q_fast - q_stock)) <= TOL, task
    assert np.max(np.abs(v_fast - v_stock)) <= TOL, task


def test_fast_step_matches_stock_robosuite_open_drawer():
    assert_same("OpenDrawer", 60)


@pytest.mark.slow
@pytest.mark.parametrize("task", list(TASKS))
def test_fast_step_matches_stock_robosuite_300_steps(task):
    assert_same(task, 300)


def test_fast_step_toggles_back_to_stock_classes():
    env = make_env("OpenDrawer", make_case("OpenDrawer", "test", 0))
    env.reset_to_case(make_case("OpenDrawer", "test", 0))
    robot = env.robots[0]
    assert getattr(type(robot), "_clo_fast", False)
    lo, hi = robot.action_limits
    assert lo.shape == (ACTION_DIM,) and robot.action_dim == ACTION_DIM
    env.fast_step = False
    env.step_action(np.zeros(ACTION_DIM))
    assert not getattr(type(robot), "_clo_fast", False)
    np.testing.assert_array_equal(robot.action_limits[0], lo)
    np.testing.assert_array_equal(robot.action_limits[1], hi)
