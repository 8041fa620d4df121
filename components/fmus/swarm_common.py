"""What every swarm-side controller FMU declares alike: the structure, the robots' state, the task outputs and the
autonomous tasks' parameters of (20)-(24), and their checks (SwarmController, PdSwarmController)."""
from __future__ import annotations

from typing import Any

from components.fmus.declarations import ParameterError, Var, all_finite, positive, require, robot_labels
from components.swarm import default_grid
from components.tasks import AutonomousTasks, distances, parse_tasks

M_TASKS = 3  # m: the master arm has 3 DOF


def structure_vars(structure: dict[str, int]) -> list[Var]:
    """The structural constants and the robots' state inputs q_r, dq_r."""
    n, r, n_o = structure["robots"], structure["dims"], structure["obstacles"]
    lab = robot_labels(n, r)
    return [
        Var("robots", "local", "Number of robots n (structural)", type="Integer", start=n),
        Var("dims", "local", "Coordinates per robot r (structural)", type="Integer", start=r),
        Var("obstacles", "local", "Number of obstacles (structural)", type="Integer", start=n_o),
        Var("q_r", "input", "Robot positions q_r", "m", n * r, labels=lab, start=default_grid(n, r)),
        Var("dq_r", "input", "Robot velocities dq_r", "m/s", n * r, labels=lab),
    ]


def plant_ports(structure: dict[str, int]) -> list[Var]:
    """The swarm plant's structure, its inputs u_r, u_e and outputs q_r, dq_r (SwarmPlant, RosSwarm)."""
    n, r = structure["robots"], structure["dims"]
    rn, lab = n * r, robot_labels(n, r)
    return [
        Var("robots", "local", "Number of robots n (structural)", type="Integer", start=n),
        Var("dims", "local", "Coordinates per robot r (structural)", type="Integer", start=r),
        Var("u_r", "input", "Control forces u_r", "N", rn, labels=lab),
        Var("u_e", "input", "External forces u_e", "N", rn, labels=lab),
        Var("q_r", "output", "Robot positions q_r", "m", rn, labels=lab, init_params=("q_r_0",)),
        Var("dq_r", "output", "Robot velocities dq_r", "m/s", rn, labels=lab, init_params=("dq_r_0",)),
    ]


def robot_parameters(structure: dict[str, int]) -> list[Var]:
    """Each robot's m_i, c_i of (3) and the swarm's initial state."""
    n, r = structure["robots"], structure["dims"]
    rn, lab = n * r, robot_labels(n, r)
    robots = tuple(f"robot {i + 1}" for i in range(n))
    return [
        Var("m", "parameter", "Mass of each robot", "kg", n, start=2.0, labels=robots),
        Var("c", "parameter", "Damping of each robot", "kg/s", n, start=1.0, min=0.0, labels=robots),
        Var("q_r_0", "parameter", "Initial positions q_r(0)", "m", rn, start=default_grid(n, r), labels=lab),
        Var("dq_r_0", "parameter", "Initial velocities dq_r(0)", "m/s", rn, start=0.0, labels=lab),
    ]


def received_X_l() -> Var:
    return Var("X_l_delayed", "input", "Master end-effector received, X_l(t - T_l)", "m", M_TASKS)


def task_outputs() -> list[Var]:
    """X_r (5) and dX_r = J_r dq_r: they depend on the robots' state only."""
    return [Var("X_r", "output", "Task values X_r = f_r(q_r), eq. (5)", size=M_TASKS, depends=("q_r",)),
            Var("dX_r", "output", "Task velocities dX_r = J_r dq_r", size=M_TASKS, depends=("q_r", "dq_r"))]


def distance_outputs(structure: dict[str, int]) -> list[Var]:
    obs = tuple(f"obstacle {j + 1}" for j in range(structure["obstacles"]))
    return [Var("d_obstacle_min", "output", "Smallest robot distance to each obstacle centre", "m",
                structure["obstacles"], depends=("q_r",), labels=obs),
            Var("d_robot_min", "output", "Smallest distance between two robots", "m", depends=("q_r",))]


def task_parameters(structure: dict[str, int]) -> list[Var]:
    """The teleoperation task list and the autonomous tasks (23)-(24), the paper's obstacles by default."""
    n_o, r = structure["obstacles"], structure["dims"]
    obs = tuple(f"obstacle {j + 1}" for j in range(n_o))
    centre_lab = tuple(f"obstacle {j + 1}, coordinate {k + 1}" for j in range(n_o) for k in range(r))
    paper_centres = [110.0, 40.0, 75.0, -2.0, 150.0, -5.0]
    centres = [(paper_centres[2 * j + k] if k < 2 and j < 3 else 0.0) for j in range(n_o) for k in range(r)]
    R_o = [22.0, 8.0, 8.0][:n_o] + [8.0] * max(0, n_o - 3)
    r_o = [16.0, 5.0, 5.0][:n_o] + [5.0] * max(0, n_o - 3)
    return [
        Var("tasks", "parameter", "Teleoperation tasks, m = 3 of mean_1..mean_r (or mean_x/y/z) and variance",
            type="String", start="mean_x mean_y variance"),
        Var("w_spread", "parameter", "Weight of the inter-robot spread task (23)", start=1.0, min=0.0),
        Var("obstacle_centre", "parameter", "Obstacle centres", "m", n_o * r, start=centres, labels=centre_lab),
        Var("R_o", "parameter", "Avoidance distance R_o of each obstacle (24)", "m", n_o, start=R_o, labels=obs),
        Var("r_o", "parameter", "Smallest safe distance r_o of each obstacle (24)", "m", n_o, start=r_o,
            labels=obs),
        Var("w_o", "parameter", "Weight of each obstacle task (R_o^2 - r_o^2: the paper's gradient)",
            size=n_o, start=[R * R - s * s for R, s in zip(R_o, r_o)], min=0.0, labels=obs),
        Var("R_c", "parameter", "Inter-robot avoidance distance R", "m", start=5.0),
        Var("r_c", "parameter", "Inter-robot collision radius r", "m", start=3.0),
        Var("w_c", "parameter", "Weight of the inter-robot collision task", start=16.0, min=0.0),
    ]


def configure_tasks(slave: Any) -> tuple[list[tuple[str, int]], AutonomousTasks]:
    """The checked task list and autonomous tasks of a swarm controller FMU (raises ParameterError)."""
    n, r = slave.structure["robots"], slave.structure["dims"]
    require(n >= 2, "robots", f"the swarm needs n >= 2 robots, got {n}")
    require(n * r > M_TASKS, "robots", f"rn = {n * r} must exceed m = {M_TASKS} (redundancy, Sec. II-B)")
    positive("R_c", slave.R_c)
    positive("r_c", slave.r_c)
    require(slave.r_c < slave.R_c, "r_c", f"must be < R_c = {slave.R_c:g}, got {slave.r_c:g}")
    positive("r_o", slave.r_o)
    for j, (R, s) in enumerate(zip(slave.R_o, slave.r_o)):
        require(s < R, f"r_o[{j + 1}]", f"must be < R_o[{j + 1}] = {R:g}, got {s:g}")
    try:
        tasks = parse_tasks(slave.tasks, r)
    except ValueError as exc:
        raise ParameterError("tasks", str(exc)) from None
    require(len(tasks) == M_TASKS, "tasks", f"must give m = {M_TASKS} tasks to match the master, got {len(tasks)}")
    require(len(set(tasks)) == len(tasks), "tasks", "lists a task twice, so J_r loses row rank")
    autonomous = AutonomousTasks(r, slave.w_spread, slave.obstacle_centre.reshape(-1, r), slave.R_o.copy(),
                                 slave.r_o.copy(), slave.w_o.copy(), slave.R_c, slave.r_c, slave.w_c)
    return tasks, autonomous


def compiled_law(slave: Any, kernel: Any, *more: Any) -> bool:
    """Run a compiled swarm law on the slave's bound ``_kernel_args`` and ``more``; True when it set the outputs,
    False where the numpy law must (no kernels, or the kernel declined: it returns a negative distance)."""
    if kernel is None:
        return False
    slave.d_robot_min = kernel(*slave._kernel_args, *more)
    if slave.d_robot_min < 0.0:
        return False
    check_forces(slave)
    return True


def check_forces(slave: Any) -> None:
    if not all_finite(slave.u_r):
        raise FloatingPointError(f"non-finite u_r at t={slave.time:.9g}")


def set_distances(slave: Any, d2_min: float, do2: Any) -> None:
    """d_obstacle_min and d_robot_min from the squared distances of AutonomousTasks.evaluate."""
    d_obstacle, slave.d_robot_min = distances(d2_min, do2)
    slave.d_obstacle_min[:] = d_obstacle
