"""Shared fixtures: the robots of example-robot-data (installed by scripts/test),
and Pinocchio models of the same URDFs with dpik's joint order mapped by name."""

import os
import pathlib
import sys

import numpy as np
import pytest

import dpik

# The repository (for the dpik program, built by cargo in target/release).
REPO = pathlib.Path(__file__).resolve().parents[3]


def robots_dir() -> pathlib.Path:
    env = os.environ.get("DPIK_ROBOTS")
    if env:
        return pathlib.Path(env)
    hits = sorted(pathlib.Path(sys.prefix).glob("**/share/example-robot-data/robots"))
    if not hits:
        pytest.fail("example-robot-data is not installed: run scripts/test")
    return hits[0]


URDFS = {
    "panda": "panda_description/urdf/panda.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "talos": "talos_data/robots/talos_reduced.urdf",
    # Three continuous joints: Pinocchio's (cos, sin) coordinates.
    "kinova": "kinova_description/robots/kinova.urdf",
}

# End-effector links of each robot.
EFFECTORS = {
    "panda": ["panda_hand_tcp"],
    "ur5": ["tool0"],
    "talos": ["gripper_left_base_link", "gripper_right_base_link", "left_sole_link", "right_sole_link"],
    "kinova": ["j2s6s200_end_effector"],
}


def urdf(name: str) -> str:
    return str(robots_dir() / URDFS[name])


@pytest.fixture(scope="session")
def robots():
    return {name: dpik.Robot.from_urdf(urdf(name)) for name in URDFS}


def random_q(robot: dpik.Robot, rng: np.random.Generator) -> np.ndarray:
    """A configuration inside the limits (±π where a joint has none)."""
    lo = np.maximum(robot.lower_limits, -np.pi)
    hi = np.minimum(robot.upper_limits, np.pi)
    return lo + (hi - lo) * rng.uniform(0.05, 0.95, robot.dof)


def talos_arms_bent(robot: dpik.Robot) -> np.ndarray:
    """Talos with its elbows bent and arms off their limits (its neutral
    configuration has straight arms resting on joint limits, a singular
    start from which a hand cannot rise)."""
    q = robot.neutral()
    for name, x in [("arm_left_4_joint", -1.5), ("arm_right_4_joint", -1.5),
                    ("arm_left_2_joint", 0.3), ("arm_right_2_joint", -0.3)]:
        q[robot.joint_names.index(name)] = x
    return q


class PinocchioModel:
    """A Pinocchio model of a URDF, with conversions from dpik's joint order
    (by name) and Pinocchio's conventions: twists linear-first, continuous
    joints as (cos, sin)."""

    def __init__(self, path: str, robot: dpik.Robot):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromUrdf(path)
        self.data = self.model.createData()
        by_name = {n: i for i, n in enumerate(robot.joint_names)}
        self.q_slots = []  # (dpik index, idx_q, nq)
        self.v_index = np.empty(robot.dof, dtype=int)  # dpik column -> pin column
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            i = by_name[self.model.names[j]]
            self.q_slots.append((i, jm.idx_q, jm.nq))
            self.v_index[i] = jm.idx_v
        assert len(self.q_slots) == robot.dof, "every dpik joint is a Pinocchio joint"

    def q(self, q_dpik: np.ndarray) -> np.ndarray:
        q = np.zeros(self.model.nq)
        for i, at, nq in self.q_slots:
            if nq == 2:
                q[at : at + 2] = np.cos(q_dpik[i]), np.sin(q_dpik[i])
            else:
                q[at] = q_dpik[i]
        return q

    def frame(self, link: str) -> int:
        fid = self.model.getFrameId(link)
        assert fid < self.model.nframes, f"Pinocchio has no frame {link}"
        return fid

    def pose(self, q_dpik: np.ndarray, link: str) -> np.ndarray:
        self.pin.framesForwardKinematics(self.model, self.data, self.q(q_dpik))
        return self.data.oMf[self.frame(link)].homogeneous.copy()

    def jacobian(self, q_dpik: np.ndarray, link: str) -> np.ndarray:
        """(6, dof) in dpik's convention: [ω; v], dpik's column order."""
        j = self.pin.computeFrameJacobian(
            self.model, self.data, self.q(q_dpik), self.frame(link), self.pin.LOCAL_WORLD_ALIGNED
        )
        return j[[3, 4, 5, 0, 1, 2]][:, self.v_index]


@pytest.fixture(scope="session")
def pinocchio_models(robots):
    return {name: PinocchioModel(urdf(name), robots[name]) for name in URDFS}
