"""eta_{k-1} and T(k-1) of the robot state: the RC's, from the command, and the robot's own only without them."""

from types import SimpleNamespace

import pytest

from comms.messages import MotionCommand
from uav_agent.agent import Agent, Progress, Task, previous_step


def cmd(**prev):
    return MotionCommand(robot=0, timestep=5, position_m=(1.0, 2.0, 40.0), position_is_offset=False, yaw_deg=0.0,
                         yaw_is_offset=False, gimbal_tilt_deg=30.0, **prev)


def task_of(c: MotionCommand, in_cfa=False) -> Task:
    # As Agent._task_of copies them, without a vehicle to ask for the pose.
    return Task(c.timestep, c.position_m, c.yaw_deg, c.gimbal_tilt_deg, in_cfa=in_cfa, eta_prev=c.eta_prev,
                timestep_prev_s=c.timestep_prev_s)


OWN = Progress(last_task=4, scs_prev=0.1, elapsed_prev_s=9.0)


def test_the_commands_cooperative_values_win_over_the_robots_own():
    assert previous_step(task_of(cmd(eta_prev=0.6, timestep_prev_s=12.5)), OWN) == (0.6, 12.5, True)
    # Zero is a value (the first timestep has no predecessor), not "unknown".
    assert previous_step(task_of(cmd(eta_prev=0.0, timestep_prev_s=0.0)), OWN) == (0.0, 0.0, True)


@pytest.mark.parametrize("prev", [{}, {"eta_prev": 0.6}, {"timestep_prev_s": 12.5}])
def test_without_them_the_robot_falls_back_to_its_own(prev):
    assert previous_step(task_of(cmd(**prev)), OWN) == (0.1, 9.0, False)


def test_cfa_steps_have_no_command_and_use_the_robots_own():
    assert previous_step(Task(6, (0.0, 0.0, 40.0), 0.0, 30.0, in_cfa=True), OWN) == (0.1, 9.0, False)


def test_the_agent_takes_them_from_the_command_into_its_task():
    # Agent._task_of needs only a pose and the local frame: stand-ins, no vehicle.
    agent = Agent.__new__(Agent)
    agent.vehicle = SimpleNamespace(sample=lambda: SimpleNamespace(position=(0.0, 0.0, -40.0), yaw_deg=0.0))
    agent.frame = SimpleNamespace(to_world=lambda n, e, d: (e, n, -d))
    agent.progress = Progress(last_task=4)
    task = agent._task_of(cmd(eta_prev=0.6, timestep_prev_s=12.5))
    assert (task.eta_prev, task.timestep_prev_s) == (0.6, 12.5)
    assert previous_step(agent._task_of(cmd()), agent.progress)[2] is False
