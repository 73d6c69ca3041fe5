"""dpik: distributed, dynamic-programming kinematic inversion for modular robots.

Conventions: world frame = the robot's root link frame; joint vectors follow
``Robot.joint_names``; poses are 4×4 homogeneous transforms (m); twists and task
rows are angular-first ``[ω; v]`` (rad/s, m/s), world axes.
"""

import os
from types import TracebackType
from typing import Any, Dict, List, Literal, Optional, Sequence, Tuple, TypedDict, Union, overload

import numpy as np
import numpy.typing as npt

from . import errors as errors
from .errors import (
    ClosedError as ClosedError,
    DpikError as DpikError,
    FaultError as FaultError,
    InternalError as InternalError,
    InvalidInputError as InvalidInputError,
    TransportError as TransportError,
    UnknownNameError as UnknownNameError,
    UrdfError as UrdfError,
    WrongThreadError as WrongThreadError,
)

__version__: str
DEFAULT_DAMPING: float
"""The damping μ used when none is given (1e-6)."""
UP_MESSAGE_BYTES: int
"""Size of the up message a PCU sends its parent (bytes)."""
DOWN_MESSAGE_BYTES: int
"""Size of the down message a PCU sends each child (bytes)."""

Vector = npt.NDArray[np.float64]
Matrix = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike

class Pcu(TypedDict):
    index: int
    name: str
    kind: Literal["root", "joint", "ynode"]
    joint: Optional[str]
    parent: Optional[int]
    children: list[int]

class Robot:
    """A robot: its movable joints (revolute, continuous, prismatic) in
    depth-first order — the order of ``q`` and ``q̇`` — and every URDF link.
    Fixed joints are folded into the links' frames."""

    @staticmethod
    def from_urdf(path: Union[str, os.PathLike[str]]) -> Robot:
        """Loads a URDF file. Raises ``UrdfError`` naming the file, line,
        joint or link at fault."""
    @staticmethod
    def from_modules(path: Union[str, os.PathLike[str]]) -> Robot:
        """The robot that a folder of module files (``*.module.urdf``, as
        ``dpik modules split`` writes them) and its ``plugs.toml`` form.
        Raises ``UrdfError`` naming the module, its file and the connector
        at fault."""
    @staticmethod
    def from_urdf_string(xml: str) -> Robot:
        """Loads a URDF document from a string."""
    @staticmethod
    def default() -> Robot:
        """The built-in Y-shaped robot (links "left_hand", "right_hand")."""
    @property
    def name(self) -> str: ...
    @property
    def dof(self) -> int:
        """Degrees of freedom: the length of ``q``."""
    @property
    def joint_names(self) -> list[str]:
        """The movable joints, in the order of ``q`` and ``q̇``."""
    @property
    def link_names(self) -> list[str]: ...
    @property
    def root_link(self) -> str:
        """The root link: the world frame."""
    @property
    def lower_limits(self) -> Vector:
        """(dof,) lower position limits (rad or m), -inf where none."""
    @property
    def upper_limits(self) -> Vector:
        """(dof,) upper position limits (rad or m), inf where none."""
    @property
    def velocity_limits(self) -> Vector:
        """(dof,) velocity limits (rad/s or m/s), inf where none."""
    @property
    def acceleration_limits(self) -> Vector:
        """(dof,) acceleration limits (rad/s² or m/s²), inf where none (a URDF
        has none; ``with_limits`` sets them)."""
    def with_limits(
        self,
        joint: str,
        *,
        lower: float | None = None,
        upper: float | None = None,
        velocity: float | None = None,
        acceleration: float | None = None,
    ) -> Robot:
        """A copy with ``joint``'s limits changed where given (``inf``: none):
        the bounds every moving tick keeps exactly. Limits no joint can have
        raise ``InvalidInputError`` naming the joint and values."""
    @property
    def mimic_joints(self) -> list[str]:
        """Joints the URDF declares as mimic; dpik drives them independently."""
    @property
    def broken_mimics(self) -> list[tuple[str, str]]:
        """Mimic relations naming no other movable joint: (mimic joint, the
        name it gives). Reported, not refused (mimics are not enforced)."""
    def neutral(self) -> Vector:
        """(dof,) a configuration inside the limits (0 where allowed)."""
    def forward_kinematics(self, q: ArrayLike, link: str) -> Matrix:
        """(4, 4) pose of ``link`` at ``q`` in the root frame (m)."""
    def jacobian(self, q: ArrayLike, link: str, tool: Optional[ArrayLike] = None) -> Matrix:
        """(6, dof) geometric Jacobian, rows ``[ω; v]`` (angular first), world
        axes, of the point at the origin of ``link ∘ tool``."""
    def pcus(self) -> list[Pcu]:
        """The PCU network, parents before children."""

class Scene:
    """Fixed obstacles in the world frame (the robot's root link), each
    named. ``pose``: a 4×4 transform (m), identity if omitted."""

    def __init__(self) -> None: ...
    @staticmethod
    def from_toml(path: Union[str, os.PathLike[str]]) -> "Scene":
        """Reads a scene file: ``[[obstacle]]`` tables (see the README)."""
    def add_box(self, name: str, size: ArrayLike, pose: Optional[ArrayLike] = None) -> None:
        """A box of edge lengths ``size`` (3,) centred at ``pose``."""
    def add_sphere(self, name: str, radius: float, pose: Optional[ArrayLike] = None) -> None: ...
    def add_cylinder(self, name: str, radius: float, length: float, pose: Optional[ArrayLike] = None) -> None:
        """Along ``pose``'s z, centred at it."""
    def add_capsule(self, name: str, radius: float, length: float, pose: Optional[ArrayLike] = None) -> None:
        """Along ``pose``'s z (``length``: its cylinder's), centred at it."""
    def add_plane(self, name: str, normal: ArrayLike, pose: Optional[ArrayLike] = None) -> None:
        """The half-space below the plane through ``pose``'s origin, outward ``normal``."""
    def add_mesh(
        self,
        name: str,
        file: Union[str, os.PathLike[str]],
        scale: Optional[ArrayLike] = None,
        pose: Optional[ArrayLike] = None,
    ) -> None:
        """The convex hull of an STL or OBJ mesh, scaled per axis."""
    @property
    def names(self) -> list[str]: ...
    def __len__(self) -> int: ...

class Proximity(TypedDict):
    a: str
    b: str
    obstacle: bool
    distance: float
    """m; negative in penetration (its depth)."""
    point_a: Vector
    point_b: Vector
    normal: Vector
    """Unit, from ``a`` towards ``b`` (world frame)."""

class Geometry:
    """A robot's collision geometry: its links' URDF ``<collision>`` solids
    (meshes as convex hulls), the self-collision pairs (every two links
    neither on one body nor joined by one joint, minus an SRDF's
    ``<disable_collisions>``, or exactly ``pairs``) and a scene."""

    def __init__(
        self,
        robot: Robot,
        *,
        srdf: Optional[Union[str, os.PathLike[str]]] = None,
        pairs: Optional[Sequence[Tuple[str, str]]] = None,
        scene: Optional[Scene] = None,
    ) -> None: ...
    @property
    def pairs(self) -> list[Tuple[str, str]]: ...
    @property
    def solids(self) -> list[Tuple[str, int]]:
        """The links with solids, and how many each has."""
    def proximities(self, q: ArrayLike, within: float = 0.05) -> list[Proximity]:
        """Every pair nearer than ``within`` (m) at ``q``, nearest points in the world frame."""

class Task:
    """An operational-space task on a link: the rows ``H`` of the tool
    point's twist ``[ω; v]`` to follow, their weights, the tool frame."""

    def __init__(
        self,
        link: str,
        kind: Literal["pose", "position", "orientation"] = "pose",
        selection: Optional[ArrayLike] = None,
        tool: Optional[ArrayLike] = None,
        weight: Union[float, ArrayLike, None] = None,
        priority: int = 1,
    ) -> None:
        """``kind``: "pose" (6 rows ``[ω; v]``), "position" (3 rows ``v``),
        "orientation" (3 rows ``ω``). ``selection``: an (m, 6) ``H``,
        1 ≤ m ≤ 6, overrides ``kind``. ``tool``: 4×4 in the link frame.
        ``weight``: one float or (m,) floats ≥ 0 (default 1). ``priority``:
        its level, 1 (the highest) to 4: met as well as it can be within the
        freedom the levels above leave (a strict hierarchy, solved exactly)."""
    @property
    def priority(self) -> int:
        """Its priority level, 1 the highest."""
    @property
    def link(self) -> str: ...
    @property
    def kind(self) -> str:
        """"pose", "position", "orientation", or "selection"."""
    @property
    def rows(self) -> int:
        """m, the length of this task's target."""
    @property
    def selection(self) -> Matrix:
        """(m, 6) ``H``."""
    @property
    def tool(self) -> Matrix:
        """(4, 4) tool frame in the link frame."""
    @property
    def weight(self) -> Vector:
        """(m,) per-row weights."""
    @staticmethod
    def relative(
        link_a: str,
        link_b: str,
        kind: Literal["pose", "position", "orientation"] = "pose",
        selection: Optional[ArrayLike] = None,
        tool: Optional[ArrayLike] = None,
        weight: Union[float, ArrayLike, None] = None,
        priority: int = 1,
    ) -> "Task":
        """A relative task: the rows act on the twist of ``link_a``'s tool
        point relative to ``link_b``, ``H X(p) (V_a − V_b)`` (world axes,
        angular first). Arguments as for ``Task``; ``tool`` is on ``link_a``.
        Solved by ``solve_velocity`` (the sequential executor) and ``solve_velocity_reference``; the
        actor runtime refuses it (``InvalidInputError``), as it does two
        relative tasks whose coupled paths share a joint."""
    @staticmethod
    def rigid(link_a: str, link_b: str) -> "Task":
        """A closed chain: ``link_a`` keeps the pose relative to ``link_b``
        it has at the first tick (weight 100 on six rows, gain 50/s)."""
    @property
    def relative_to(self) -> Optional[str]:
        """The other link of a relative task, else ``None``."""
    @property
    def rigid_hold(self) -> bool:
        """True for ``Task.rigid``."""

def split_modules(
    urdf: Union[str, os.PathLike[str]],
    dir: Union[str, os.PathLike[str]],
    prefix: str = "",
) -> list[str]:
    """Cuts a URDF into module files in ``dir`` (one per movable joint with
    the links fixed to it, and the base: the root link; every name prefixed
    with ``prefix``) and writes ``dir/plugs.toml``. Returns the modules'
    names, the base first."""

@overload
def solve_velocity(
    robot: Robot,
    q: ArrayLike,
    tasks: Sequence[Task],
    targets: Sequence[ArrayLike],
    damping: Union[float, ArrayLike, None] = None,
    return_cost: Literal[False] = False,
    dt: Optional[float] = None,
) -> Vector: ...
@overload
def solve_velocity(
    robot: Robot,
    q: ArrayLike,
    tasks: Sequence[Task],
    targets: Sequence[ArrayLike],
    damping: Union[float, ArrayLike, None] = None,
    *,
    return_cost: Literal[True],
    dt: Optional[float] = None,
) -> Tuple[Vector, float]: ...
@overload
def solve_velocity(
    robot: Robot,
    q: ArrayLike,
    tasks: Sequence[Task],
    targets: Sequence[ArrayLike],
    damping: Union[float, ArrayLike, None] = None,
    *,
    return_cost: Literal["levels"],
    dt: Optional[float] = None,
) -> Tuple[Vector, Vector]: ...
def solve_velocity(
    robot: Robot,
    q: ArrayLike,
    tasks: Sequence[Task],
    targets: Sequence[ArrayLike],
    damping: Union[float, ArrayLike, None] = None,
    return_cost: Union[bool, Literal["levels"]] = False,
    dt: Optional[float] = None,
) -> Union[Vector, Tuple[Vector, float], Tuple[Vector, Vector]]:
    """One DP tick by the sequential executor: ``q̇`` (dof,) minimizing
    ``Σ‖θ̄_t − H_t J_t q̇‖²_W + Σ μ_i q̇_i²``; with ``return_cost=True`` also
    that minimum, with ``return_cost="levels"`` each priority level's (L,),
    level 1 first (the damping in the lowest's). Tasks at several levels
    are solved lexicographically (always in square-root form). ``targets``: per task its ``θ̄`` (task.rows,), rad/s and
    m/s. ``damping``: μ ≥ 0, one float or (dof,); default 1e-6 (below 1e-6
    on any joint, μ = 0 included, the tick runs in square-root form, exact
    without damping too). With ``dt`` (s, > 0) the tick of that period:
    each joint's position and speed limits (and acceleration limit, from
    the q̇ of the last call) are exact bounds of it; without, the unbounded
    optimum."""

@overload
def solve_velocity_reference(
    robot: Robot,
    q: ArrayLike,
    tasks: Sequence[Task],
    targets: Sequence[ArrayLike],
    damping: Union[float, ArrayLike, None] = None,
    return_cost: Literal[False] = False,
) -> Vector: ...
@overload
def solve_velocity_reference(
    robot: Robot,
    q: ArrayLike,
    tasks: Sequence[Task],
    targets: Sequence[ArrayLike],
    damping: Union[float, ArrayLike, None] = None,
    *,
    return_cost: Literal[True],
) -> Tuple[Vector, float]: ...
@overload
def solve_velocity_reference(
    robot: Robot,
    q: ArrayLike,
    tasks: Sequence[Task],
    targets: Sequence[ArrayLike],
    damping: Union[float, ArrayLike, None] = None,
    *,
    return_cost: Literal["levels"],
) -> Tuple[Vector, Vector]: ...
def solve_velocity_reference(
    robot: Robot,
    q: ArrayLike,
    tasks: Sequence[Task],
    targets: Sequence[ArrayLike],
    damping: Union[float, ArrayLike, None] = None,
    return_cost: Union[bool, Literal["levels"]] = False,
) -> Union[Vector, Tuple[Vector, float], Tuple[Vector, Vector]]:
    """The same optimum by the centralized reference solver (QR; where some
    μ = 0, the minimum-norm minimizer by column-pivoted QR; with several
    priority levels, successive null-space projections)."""

class Trajectory:
    """A path of a task's tool frame that the task's PCU holds and samples
    at its own tick time (s since ``Runtime.track`` began). Positions in m,
    world (root) frame."""

    @staticmethod
    def circle(
        center: ArrayLike,
        radius: float,
        frequency: float,
        axis: Optional[ArrayLike] = None,
        start: Optional[ArrayLike] = None,
        orientation: Optional[ArrayLike] = None,
    ) -> Trajectory:
        """A circle of ``radius`` m at ``frequency`` Hz about ``axis`` (default
        z) through ``center``, from ``center + radius · start`` (default x), at
        a constant ``orientation`` (3×3 or 4×4; identity if omitted)."""
    @staticmethod
    def line(start: ArrayLike, end: ArrayLike, duration: float) -> Trajectory:
        """A straight line between two 4×4 poses in ``duration`` s, eased."""
    @staticmethod
    def waypoints(times: ArrayLike, poses: Sequence[ArrayLike]) -> Trajectory:
        """Timed 4×4 waypoints (1 to 16; times increasing): positions by a C¹
        cubic spline, orientations by slerp."""
    @property
    def duration(self) -> float:
        """How long it moves (s); inf for a circle."""
    def sample(self, t: float) -> Tuple[Matrix, Vector]:
        """The desired 4×4 pose and feed-forward twist ``[ω; v]`` at ``t`` s."""

class TaskOutcome(TypedDict):
    link: str
    lost: bool
    position_error: float
    orientation_error: float
    reached: bool
    ticks: Optional[int]

class Sweeps(TypedDict):
    """The sweeps a run's ticks took for their joint bounds: per tick on
    average and at most, and the ticks that ran out of them (those moved at
    their last feasible point)."""
    mean: float
    max: int
    exhausted: int

class Reached(TypedDict):
    ticks: int
    position_error: float
    orientation_error: float
    converged: bool
    unreachable: bool
    speed: float
    """The largest joint speed of the last tick (rad/s or m/s): near 0
    where the robot rests; an out-of-reach target near a singularity with
    little damping may keep joints moving back and forth."""
    held: int
    sweeps: Sweeps
    tasks: list[TaskOutcome]

class TrackError(TypedDict):
    link: str
    lost: bool
    max_position_error: float
    rms_position_error: float
    max_orientation_error: float

class Tracked(TypedDict):
    ticks: int
    held: int
    sweeps: Sweeps
    tasks: list[TrackError]

class Stats(TypedDict):
    ticks: int
    latency_p50_us: float
    latency_p99_us: float
    latency_max_us: float
    messages_per_tick: int
    bytes_per_tick: int
    up_bytes: int
    down_bytes: int
    coupled_messages_per_tick: int
    coupled_bytes: int
    placement: str
    workers: int
    transport: str
    edges_in_memory: int
    edges_transported: int
    edges_over_zenoh: int
    missed_periods: int

class Runtime:
    """A running network of PCU actors placed on worker threads
    (``placement``: ``"threads:auto"``, ``"threads:N"`` or ``"pcu"``) or on
    worker processes (``"processes:N"``, each ``python -m dpik worker``), or
    on what a placement file names (``"FILE.toml"``: threads, worker
    processes, workers on other hosts over Zenoh),
    messages between workers over iceoryx2 shared memory or in-process
    channels. A context manager; use it from the thread that made it."""

    def __init__(
        self,
        robot: Robot,
        tasks: Sequence[Task],
        damping: Union[float, ArrayLike, None] = None,
        transport: Literal["iceoryx2", "inproc"] = "iceoryx2",
        cpus: Optional[Sequence[int]] = None,
        deadline: float = 0.5,
        mcap: Union[str, os.PathLike[str], None] = None,
        live: Optional[str] = None,
        placement: str = "threads:auto",
        zenoh_listen: Sequence[str] = (),
        zenoh_connect: Sequence[str] = (),
    ) -> None:
        """``mcap``: log every tick to this MCAP file (Foxglove opens it);
        ``live``: serve a live view at ``"HOST:PORT"`` (the Foxglove WebSocket
        protocol; ``"127.0.0.1:8765"`` is Foxglove's default), the closed
        loops then keeping to the wall clock."""
    @staticmethod
    def connect(
        base: str,
        tasks: Sequence[Task],
        damping: Union[float, ArrayLike, None] = None,
        deadline: float = 0.5,
        zenoh_listen: Sequence[str] = (),
        zenoh_connect: Sequence[str] = (),
        within: float = 10.0,
        on_loss: Literal["stop", "continue"] = "stop",
    ) -> Runtime:
        """The runtime of the robot that running module processes
        (``dpik modules run``, ``python -m dpik modules run``) form: the
        modules alive on the Zenoh network ``zenoh_connect`` reaches that
        hang from the module ``base``, each PCU on its module (placement
        ``"modules:BASE"``). Waits up to ``within`` s for the base. Raises
        ``UrdfError`` naming the module and connector of a bad plug. It
        follows the modules as they join and leave, at tick boundaries
        (``events()`` says what changed, ``robot`` is the robot now). A
        module lost while the robot runs fails that tick (``FaultError``,
        every joint at zero velocity); then with ``on_loss="stop"`` every
        tick fails until ``recover()``, with ``"continue"`` the modules that
        remain serve their remaining tasks. A task on a link that left keeps
        its index, has no error and is ``"lost"`` in the results."""
    def events(self) -> List[Dict[str, Any]]:
        """The changes of a robot of modules since the last call, each a
        dict: ``kind`` (``"joined"``, ``"left"``, ``"refused"``), ``tick`` (the
        first tick of the new structure), ``message``, and ``modules``,
        ``lost_tasks``, ``asked`` (joined, left) or ``module``, ``reason``
        (refused). Always empty for a runtime of a robot."""
    def recover(self) -> None:
        """After a ``FaultError``: every PCU commands zero velocity, takes
        the poses again and the runtime runs on (until then every call but
        ``close()`` raises ``FaultError`` saying it faulted). For a robot of
        modules after a module was lost with ``on_loss="stop"``: the modules
        that remain run from the next tick."""
    @property
    def robot(self) -> Robot:
        """The robot it runs (for ``Runtime.connect``: the one the modules
        form now)."""
    @property
    def dof(self) -> int: ...
    @property
    def live_port(self) -> Optional[int]:
        """The port the live view listens on (None without one)."""
    @property
    def closed(self) -> bool: ...
    @property
    def positions(self) -> Vector:
        """(dof,) joint positions after the last tick."""
    @property
    def velocities(self) -> Vector:
        """(dof,) joint velocities of the last tick."""
    @property
    def cost(self) -> float:
        """The root's optimal cost of the last tick (over every level)."""
    @property
    def level_costs(self) -> Vector:
        """(L,) each priority level's optimal cost of the last tick."""
    def set_positions(self, q: ArrayLike) -> None: ...
    def step_velocity(self, targets: Sequence[ArrayLike]) -> Vector:
        """One distributed tick, no integration: ``q̇`` (dof,), equal to
        ``solve_velocity`` at the same positions, bit for bit."""
    def reach(
        self,
        poses: Sequence[Optional[ArrayLike]],
        dt: float = 0.001,
        gain: float = 50.0,
        max_ticks: int = 20000,
        tol: float = 1e-5,
        tol_orientation: float = 1e-4,
        max_speed: Optional[float] = 0.5,
        max_rate: Optional[float] = 1.0,
    ) -> Reached:
        """Closed-loop IK toward one 4×4 tool pose per task (None: hold still),
        until every task is within ``tol`` m / ``tol_orientation`` rad, the
        robot stalls short of them (``unreachable``), or ``max_ticks`` ran.
        The joints' limits are hard bounds (exact, ALGORITHM.md §12), the
        joint-ticks held at them counted (``held``); ``max_speed`` (m/s) and ``max_rate`` (rad/s) bound the feedback (None: unbounded).
        The defaults are dpik's, the CLI's too."""
    def track(
        self,
        trajectories: Sequence[Union[Trajectory, ArrayLike, None]],
        duration: float,
        dt: float = 0.001,
        gain: float = 50.0,
        settle: float = 1.0,
        max_speed: Optional[float] = 0.5,
        max_rate: Optional[float] = 1.0,
    ) -> Tracked:
        """Tracks one trajectory per task (a 4×4 pose: hold it; None: zero
        velocity) for ``duration`` s; errors measured after ``settle`` s."""
    def stop(self) -> None:
        """Every joint commands zero velocity."""
    def set_locked(self, joint: str, locked: bool) -> None: ...
    def set_max_sweeps(self, sweeps: int) -> None:
        """The most sweeps a tick of joint bounds may run (at least 1; 16
        unless set): a tick that runs out moves at the last feasible point
        (counted in ``reach``'s and ``track``'s ``sweeps``)."""
    def stats(self) -> Stats: ...
    def close(self) -> None:
        """Joins every PCU thread and removes every shared-memory resource."""
    def __enter__(self) -> Runtime: ...
    def __exit__(
        self,
        exc_type: Optional[type[BaseException]],
        exc: Optional[BaseException],
        tb: Optional[TracebackType],
    ) -> bool: ...
