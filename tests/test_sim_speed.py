"""The fast step path (``KitchenEnv.fast_step``) leaves the dynamics exactly as robosuite's stock
path: same case, same actions -> the same joint positions (and velocities). The fast path is
built to be bit-identical (same floating-point operations on the same arrays); the issue's
contract is 1e-6 after 300 steps on every task, checked against an unmodified env."""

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


def _env(task: str, fast: bool):
    env = make_env(task, make_case(task, "test", 0))
    env.fast_step = fast
    env.reset_to_case(make_case(task, "test", 0))
    return env


def _run(env, steps: int) -> tuple[np.ndarray, np.ndarray]:
    for a in action_sequence(steps):
        env.step_action(a)
    return np.array(env.sim.data.qpos), np.array(env.sim.data.qvel)


def rollout(task: str, fast: bool, steps: int) -> tuple[np.ndarray, np.ndarray]:
    return _run(_env(task, fast), steps)


def assert_same(task: str, steps: int, exact: bool = False) -> None:
    q_fast, v_fast = rollout(task, True, steps)
    q_stock, v_stock = rollout(task, False, steps)
    if exact:
        np.testing.assert_array_equal(q_fast, q_stock, err_msg=task)
        np.testing.assert_array_equal(v_fast, v_stock, err_msg=task)
    assert np.max(np.abs(q_fast - q_stock)) <= TOL, task
    assert np.max(np.abs(v_fast - v_stock)) <= TOL, task


@pytest.mark.parametrize("task", ["OpenDrawer", "TurnOffSinkFaucet"])
def test_fast_step_is_bit_identical_to_stock_robosuite(task):
    # TurnOffSinkFaucet's first step after reset reads the controllers' state from the reset
    # (robosuite's new_update flag): a fast path that re-read it differed there by one ulp
    assert_same(task, 30, exact=True)


@pytest.mark.slow
@pytest.mark.parametrize("task", list(TASKS))
def test_fast_step_matches_stock_robosuite_300_steps(task):
    assert_same(task, 300)


def test_fast_step_after_restore_matches_stock():
    """A recorded step 0 restored (demo replay's path: composite controller reset, no settle)."""
    src = _env("OpenDrawer", True)
    _run(src, 20)
    xml, state = src.model_xml(), np.array(src.sim.get_state().flatten())
    ctrl_state, case = src.controller_state(), src.case
    results = []
    for fast in (True, False):
        env = make_env("OpenDrawer", case)
        env.fast_step = fast
        env.restore(xml, state, case, controller_state=ctrl_state)
        results.append(_run(env, 20))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])


def test_fast_step_toggles_back_to_stock_classes():
    env = _env("OpenDrawer", True)
    robot = env.robots[0]
    env.step_action(np.zeros(ACTION_DIM))
    assert getattr(type(robot), "_clo_fast", False)
    assert all(
        getattr(type(c), "_clo_fast", False)
        for n, c in robot.composite_controller.part_controllers.items()
        if n in ("right", "torso")
    )
    lo, hi = robot.action_limits
    assert lo.shape == (ACTION_DIM,) and robot.action_dim == ACTION_DIM
    env.fast_step = False
    env.step_action(np.zeros(ACTION_DIM))
    assert not getattr(type(robot), "_clo_fast", False)
    assert not any(getattr(type(c), "_clo_fast", False) for c in robot.composite_controller.part_controllers.values())
    np.testing.assert_array_equal(robot.action_limits[0], lo)
    np.testing.assert_array_equal(robot.action_limits[1], hi)


def test_substeps_run_the_compiled_controllers():
    """Between policy steps the arm's OSC and the torso run as compiled calls; a silent fallback to
    the Python bodies would keep the dynamics and lose most of the speed."""
    env = _env("OpenDrawer", True)
    env.step_action(np.zeros(ACTION_DIM))
    writers = env.robots[0]._plan().writers
    owners = sorted(w.__qualname__.split(".")[0] for w in writers)
    assert owners == ["FastJointPosition", "FastOSC"], owners
    assert env.robots[0]._plan().substep_origins == []


def test_fast_reset_skips_only_the_robot_only_compile():
    """The fast path's reset does not compile the robot on its own (robosuite never reads that
    model); the stock path does, and robosuite's method is back in place after either reset."""
    from robosuite.models.robots import RobotModel

    original = RobotModel.set_mujoco_model
    env = _env("OpenDrawer", fast=True)
    assert env.robots[0].robot_model.mujoco_model is None
    assert RobotModel.set_mujoco_model is original
    env.fast_step = False
    env.reset_to_case(make_case("OpenDrawer", "test", 1))
    assert env.robots[0].robot_model.mujoco_model is not None
    assert RobotModel.set_mujoco_model is original
