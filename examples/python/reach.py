"""dpik from Python, as a new user meets it.

    python examples/python/reach.py [ROBOT.urdf LINK]

Without arguments it uses dpik's built-in Y-shaped robot and moves both hands;
with a URDF and a link name it moves that link. It
1. loads the robot and prints its PCU network,
2. solves one velocity tick two ways (the distributed DP, the centralized
   reference) and shows they agree,
3. starts the actor runtime (one thread per joint, shared memory between them)
   and drives the end-effector(s) to a target pose 5 cm up, turned 0.2 rad.
"""

import sys

import numpy as np

import dpik


def shifted(pose: np.ndarray, up: float, yaw: float) -> np.ndarray:
    """``pose`` moved ``up`` metres along world z and turned ``yaw`` rad about it."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = pose.copy()
    out[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ pose[:3, :3]
    out[2, 3] += up
    return out


def main() -> int:
    if len(sys.argv) == 3:
        robot = dpik.Robot.from_urdf(sys.argv[1])
        links = [sys.argv[2]]
    else:
        robot = dpik.Robot.default()
        links = ["left_hand", "right_hand"]
    print(robot)
    for p in robot.pcus():
        print(f"  PCU {p['index']:2d} {p['kind']:5s} {p['name']}")

    # Away from the straight-arm singularity of the neutral configuration.
    q = np.clip(robot.neutral() + 0.3, robot.lower_limits, robot.upper_limits)
    tasks = [dpik.Task(link, kind="pose") for link in links]
    # θ̄ per task: [ω; v] in world axes (rad/s, m/s): rise 5 cm/s, no rotation.
    targets = [np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05]) for _ in tasks]
    qdot, cost = dpik.solve_velocity(robot, q, tasks, targets, damping=1e-6, return_cost=True)
    ref = dpik.solve_velocity_reference(robot, q, tasks, targets, damping=1e-6)
    print(f"one tick: |q̇| = {np.linalg.norm(qdot):.4f}, cost = {cost:.3e}, "
          f"max |DP − centralized| = {np.abs(qdot - ref).max():.1e}")

    goals = [shifted(robot.forward_kinematics(q, link), 0.05, 0.2) for link in links]
    with dpik.Runtime(robot, tasks, damping=1e-6) as rt:
        rt.set_positions(q)
        result = rt.reach(goals, dt=0.001, gain=50.0, max_ticks=5000, tol=1e-5)
        stats = rt.stats()
        q = rt.positions
    print(f"reach: converged={result['converged']} in {result['ticks']} ticks, "
          f"position error {result['position_error']:.2e} m, "
          f"orientation error {result['orientation_error']:.2e} rad")
    print(f"ticks: p50 {stats['latency_p50_us']:.0f} µs, p99 {stats['latency_p99_us']:.0f} µs; "
          f"{stats['messages_per_tick']} messages, {stats['bytes_per_tick']} bytes per tick")
    for link, goal in zip(links, goals):
        err = np.linalg.norm(robot.forward_kinematics(q, link)[:3, 3] - goal[:3, 3])
        print(f"  {link}: {err * 1e3:.4f} mm from its goal")
    return 0 if result["converged"] else 1


if __name__ == "__main__":
    sys.exit(main())
