"""Fig. 6.11: a learned policy's motor commands against the accelerometer readings it acts on."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from superball.control.policies import load_policy_controller
from superball.io.figures import pyplot
from superball.model import get_robot
from superball.physics.mujoco_sim import Simulator


def signals_figure(path, robot_name: str, out, duration: float = 20.0, safety=None, seed: int = 0) -> dict:
    """Fig. 6.11: a policy's motor commands against the bar-axis accelerometer readings it acts on,
    over ``duration`` [s] of one normal-condition trial from the first ring face; writes ``out`` (PNG)."""

    robot = get_robot(robot_name)
    sim = Simulator(robot)
    ctrl = load_policy_controller(path, robot, seed=seed, safety=safety)
    ring = list(robot.ring.faces if robot.ring else [sim.default_face()])
    state = sim.reset(face=ring[0], seed=seed)
    times, cmds, accs = [], [], []
    for _ in range(int(round(duration / sim.control_dt))):
        u = ctrl(sim.time, state)
        times.append(sim.time)
        cmds.append(sim.nominal_rest - u)  # retraction [m]
        accs.append(state.imu_acc[:, 2])  # type: ignore[index]  # the simulator reads its IMUs at every step
        state = sim.step(u)
    t, cmd, acc = np.array(times), np.array(cmds), np.array(accs)
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    a1.plot(t, cmd * 100, lw=0.9)
    a1.set_ylabel("motor command:\nretraction [cm]")
    a2.plot(t, acc, lw=0.8)
    a2.set_ylabel("bar-axis acceleration\n[m/s$^2$]")
    a2.set_xlabel("time [s]")
    a1.set_title(f"{Path(path).name}: 12 motor commands (top) and the 12 end-cap accelerometers (bottom)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return {"time_s": t.tolist(), "retraction_m": cmd.tolist(), "bar_acc_m_s2": acc.tolist()}
