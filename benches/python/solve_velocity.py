"""dpik.solve_velocity against the usual Python route, side by side in one run.

    .venv/bin/python benches/python/solve_velocity.py   (scripts/bench runs it)

The usual route: Pinocchio's frame Jacobians (LOCAL_WORLD_ALIGNED, one
forward-kinematics pass) stacked, then numpy's damped least squares
q̇ = Jᵀ (J Jᵀ + μ I)⁻¹ θ̄. dpik: one DP tick by the sequential executor, the
call as a user makes it (numpy in, numpy out, GIL released). Both see a new q
at every call (16 configurations in turn) and solve the same problem; the
script checks that they agree before timing. The routes take turns, one
block of calls each, 15 times over; per case it prints the best block's
per-call time of each route (the least disturbed by the rest of the machine,
as timeit advises), and a markdown table row.
"""

import itertools
import os
import pathlib
import sys
import timeit

import numpy as np
import pinocchio as pin

import dpik

MU = 1e-6
CASES = {
    "panda": ("panda_description/urdf/panda.urdf", ["panda_hand_tcp"]),
    "talos_2hands": ("talos_data/robots/talos_reduced.urdf", ["gripper_left_base_link", "gripper_right_base_link"]),
    "talos_4ee": (
        "talos_data/robots/talos_reduced.urdf",
        ["gripper_left_base_link", "gripper_right_base_link", "left_sole_link", "right_sole_link"],
    ),
}


def robots_dir() -> pathlib.Path:
    env = os.environ.get("DPIK_ROBOTS")
    if env:
        return pathlib.Path(env)
    return sorted(pathlib.Path(sys.prefix).glob("**/share/example-robot-data/robots"))[0]


def per_call_us(fns, number: int, repeat: int = 15) -> list[float]:
    """Best per-call time (µs) of each function, timed in turn, `repeat` blocks of `number` calls."""
    best = [float("inf")] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            best[i] = min(best[i], timeit.timeit(fn, number=number) / number * 1e6)
    return best


def case(name: str, rel: str, links: list[str]):
    path = str(robots_dir() / rel)
    robot = dpik.Robot.from_urdf(path)
    model = pin.buildModelFromUrdf(path)
    data = model.createData()
    assert model.nq == model.nv == robot.dof, "no continuous joints in these robots"
    order = [robot.joint_names.index(model.names[j]) for j in range(1, model.njoints)]
    fids = [model.getFrameId(link) for link in links]
    tasks = [dpik.Task(link) for link in links]
    rng = np.random.default_rng(0)
    lo, hi = np.maximum(robot.lower_limits, -np.pi), np.minimum(robot.upper_limits, np.pi)
    qs = [lo + (hi - lo) * rng.uniform(0.1, 0.9, robot.dof) for _ in range(16)]
    qs_pin = [q[order] for q in qs]  # dpik order -> Pinocchio order
    targets = [rng.normal(size=6) for _ in links]
    # Pinocchio twists are linear-first: the same targets as [v; ω].
    theta_pin = np.concatenate([np.concatenate([t[3:], t[:3]]) for t in targets])
    eye = MU * np.eye(6 * len(links))

    def pinocchio_numpy(q):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = np.vstack([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in fids])
        return J.T @ np.linalg.solve(J @ J.T + eye, theta_pin)

    # Same problem, same answer (Pinocchio's in its own joint order).
    a = dpik.solve_velocity(robot, qs[0], tasks, targets, damping=MU)
    b = pinocchio_numpy(qs_pin[0])
    assert np.allclose(a[order], b, atol=1e-8 * np.linalg.norm(b)), (a[order], b)

    Js = []
    for q in qs_pin:
        pinocchio_numpy(q)
        Js.append(np.vstack([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in fids]))

    cyc = itertools.cycle(range(16))
    t_dpik, t_pin, t_numpy, t_loop = per_call_us(
        [
            lambda: dpik.solve_velocity(robot, qs[next(cyc)], tasks, targets, MU),
            lambda: pinocchio_numpy(qs_pin[next(cyc)]),
            lambda: (lambda J: J.T @ np.linalg.solve(J @ J.T + eye, theta_pin))(Js[next(cyc)]),
            lambda: (qs[next(cyc)], qs_pin[next(cyc)]),
        ],
        5000,
    )
    return name, robot.dof, 6 * len(links), t_dpik, t_pin, t_numpy, t_loop


def main() -> None:
    rows = [case(name, *spec) for name, spec in CASES.items()]
    print("| case | dof | task rows | dpik.solve_velocity | Pinocchio + numpy DLS | of which numpy | speed-up |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, dof, m, d, p, n, _ in rows:
        print(f"| {name} | {dof} | {m} | {d:.2f} µs | {p:.2f} µs | {n:.2f} µs | {p / d:.1f}× |")
    print(f"(timing-loop overhead, in every column: {rows[0][-1]:.2f} µs)")


if __name__ == "__main__":
    main()
