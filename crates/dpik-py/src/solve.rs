//! `dpik.solve_velocity` (one DP tick by the sequential executor) and
//! `dpik.solve_velocity_reference` (the centralized oracle).
//! A robot's executors are cached (`cache.rs`).

use crate::convert::{invalid, is_number, to_py, vector, vector_with, Item};
use crate::robot::PyRobot;
use crate::task::PyTask;
use dpik::{oracle, Damping, Error, Sequential, TaskSpec};
use dpik_py_macros::guarded;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyFloat, PyTuple};
use std::sync::PoisonError;

/// The arguments of one velocity solve, read from Python.
pub struct Problem {
    pub q: Vec<f64>,
    pub tasks: Vec<Py<PyTask>>,
    /// Every task's target, in task order.
    pub targets: Vec<Target>,
    /// μ, of the right length if per joint.
    pub damping: Damping,
}

impl Problem {
    pub fn specs(&self) -> Vec<TaskSpec> {
        self.tasks.iter().map(|t| t.get().spec.clone()).collect()
    }
}

/// `tasks`: a sequence of `dpik.Task`.
pub fn task_list(tasks: &Bound<'_, PyAny>) -> PyResult<Vec<Py<PyTask>>> {
    let mut out = Vec::new();
    for (i, t) in tasks
        .try_iter()
        .map_err(|_| invalid("tasks", "expected a sequence of dpik.Task"))?
        .enumerate()
    {
        let t = t?;
        let task = t.cast::<PyTask>().map_err(|_| {
            invalid(
                Item("tasks", i),
                format!(
                    "expected a dpik.Task, got {}",
                    t.get_type().name().map_or("?".into(), |n| n.to_string())
                ),
            )
        })?;
        out.push(task.clone().unbind());
    }
    Ok(out)
}

/// One task's `θ̄`: a task has at most 6 rows, so no allocation.
#[derive(Clone, Copy)]
pub struct Target {
    values: [f64; 6],
    rows: usize,
}

impl Target {
    /// The task's `rows` values.
    pub fn values(&self) -> &[f64] {
        &self.values[..self.rows]
    }
}

/// `targets`: one vector of `task.rows` values per task.
pub fn target_list(targets: &Bound<'_, PyAny>, tasks: &[Py<PyTask>]) -> PyResult<Vec<Target>> {
    let mut out = Vec::with_capacity(tasks.len());
    let mut items = targets
        .try_iter()
        .map_err(|_| invalid("targets", "expected a sequence of arrays, one per task"))?;
    while let Some(x) = items.next() {
        let (i, x) = (out.len(), x?);
        let Some(task) = tasks.get(i) else {
            // The rest counted from the same iterator, for the message.
            return Err(count_mismatch(tasks.len(), i + 1 + items.count()));
        };
        let rows = task.get().spec.task.rows();
        let mut values = [0.0; 6];
        vector_with(x.as_any(), Item("targets", i), Some(rows), |s| {
            values[..rows].copy_from_slice(s)
        })?;
        out.push(Target { values, rows });
    }
    if out.len() != tasks.len() {
        return Err(count_mismatch(tasks.len(), out.len()));
    }
    Ok(out)
}

fn count_mismatch(tasks: usize, got: usize) -> PyErr {
    invalid(
        "targets",
        format!("expected one array per task ({tasks}), got {got}"),
    )
}

/// `damping`: one μ ≥ 0 for every joint, or one per joint; `None` for
/// [`Damping::DEFAULT_MU`].
pub fn damping_of(damping: Option<&Bound<'_, PyAny>>, dof: usize) -> PyResult<Damping> {
    let Some(damping) = damping else {
        return Ok(Damping::default());
    };
    if is_number(damping) {
        let mu: f64 = damping
            .extract()
            .map_err(|e| invalid("damping", format!("not a number: {e}")))?;
        return Ok(Damping::Uniform(mu));
    }
    Ok(Damping::PerJoint(vector(damping, "damping", Some(dof))?))
}

impl Problem {
    pub fn read(
        robot: &PyRobot,
        q: &Bound<'_, PyAny>,
        tasks: &Bound<'_, PyAny>,
        targets: &Bound<'_, PyAny>,
        damping: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Problem> {
        let dof = robot.structure.dof();
        let q = robot.positions(q)?;
        let tasks = task_list(tasks)?;
        let targets = target_list(targets, &tasks)?;
        let damping = damping_of(damping, dof)?;
        Ok(Problem {
            q,
            tasks,
            targets,
            damping,
        })
    }
}

/// `q̇`, or `(q̇, cost)` if asked.
/// What a solve returns besides `q̇`: `return_cost` False (nothing), True
/// (the optimal cost, summed over the priority levels) or "levels" (each
/// level's, an `(L,)` array, level 1 first).
#[derive(Clone, Copy, PartialEq)]
enum Wanted {
    Nothing,
    Total,
    Levels,
}

impl Wanted {
    fn read(x: &Bound<'_, PyAny>) -> PyResult<Wanted> {
        if let Ok(b) = x.extract::<bool>() {
            return Ok(if b { Wanted::Total } else { Wanted::Nothing });
        }
        match x.extract::<String>() {
            Ok(s) if s == "levels" => Ok(Wanted::Levels),
            _ => Err(invalid(
                "return_cost",
                format!("expected False, True or \"levels\", got {x}"),
            )),
        }
    }
}

fn answer<'py>(
    py: Python<'py>,
    qdot: Vec<f64>,
    costs: &[f64],
    wanted: Wanted,
) -> PyResult<Bound<'py, PyAny>> {
    let qdot = PyArray1::from_slice(py, &qdot).into_any();
    let cost = match wanted {
        Wanted::Nothing => return Ok(qdot),
        Wanted::Total => PyFloat::new(py, dpik_core::total(costs)).into_any(),
        Wanted::Levels => PyArray1::from_slice(py, costs).into_any(),
    };
    Ok(PyTuple::new(py, [qdot, cost])?.into_any())
}

/// One tick of the distributed DP kinematic inversion, run in-process by the
/// sequential executor (the same PCU code and messages as the runtime).
///
/// `q`: joint positions `(dof,)` (rad or m, `robot.joint_names` order);
/// `tasks`: a list of `dpik.Task`; `targets`: per task, its desired `θ̄`
/// `(task.rows,)` (rad/s and m/s, world axes, `[ω; v]` rows of `H`);
/// `damping`: μ ≥ 0, one float or `(dof,)`. Returns `q̇` `(dof,)`, and with
/// `return_cost=True` also the optimal cost `Σ‖θ̄ − H J q̇‖²_W + Σ μ q̇²`;
/// with `return_cost="levels"`, each priority level's (ALGORITHM.md §10,
/// the damping in the lowest's), an `(L,)` array. Tasks at several levels
/// are solved lexicographically: level 1 as well as it can be, level 2
/// within its freedom, and so on. With `dt` (s, > 0) the tick is the one of
/// that period: each joint's position and speed limits (and acceleration
/// limit, from the `q̇` of the last call) are exact bounds of it
/// (ALGORITHM.md §12); without, the unbounded optimum.
#[guarded]
#[pyfunction]
#[pyo3(signature = (robot, q, tasks, targets, damping = None, return_cost = None, dt = None))]
#[allow(clippy::too_many_arguments)]
pub fn solve_velocity<'py>(
    py: Python<'py>,
    robot: &Bound<'py, PyRobot>,
    q: &Bound<'py, PyAny>,
    tasks: &Bound<'py, PyAny>,
    targets: &Bound<'py, PyAny>,
    damping: Option<&Bound<'py, PyAny>>,
    return_cost: Option<&Bound<'py, PyAny>>,
    dt: Option<f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let wanted = return_cost.map_or(Ok(Wanted::Nothing), Wanted::read)?;
    let dt = match dt {
        None => 0.0,
        Some(dt) if dt.is_finite() && dt > 0.0 => dt,
        Some(dt) => {
            return Err(crate::convert::raise(
                "InvalidInputError",
                format!("dt: {dt} is not a period (finite, > 0 s)"),
            ))
        }
    };
    let r = robot.get();
    let p = Problem::read(r, q, tasks, targets, damping)?;
    let ids: Vec<u64> = p.tasks.iter().map(|t| t.get().id).collect();
    let (qdot, cost) = py
        .detach(|| {
            let mut cache = r.solvers.lock().unwrap_or_else(PoisonError::into_inner);
            let solver = cache.get(&ids, &p.damping, || {
                Sequential::new(&r.structure, &p.specs(), &p.damping)
            })?;
            let out = (|| {
                let exec = &mut solver.exec;
                exec.set_positions(&p.q)?;
                for i in 0..p.tasks.len() {
                    exec.set_velocity_target(i, p.targets[i].values())?;
                }
                let gammas = exec.tick(dt)?.gammas.clone();
                Ok::<_, Error>((exec.velocities(), gammas))
            })();
            if out.is_err() {
                cache.forget_first();
            }
            out
        })
        .map_err(to_py)?;
    answer(py, qdot, &cost, wanted)
}

/// The same optimum by the centralized reference solver (stacked task
/// Jacobians, weighted damped least squares by QR; where some μ = 0, the
/// minimum-norm minimizer by column-pivoted QR; with several priority
/// levels, the lexicographic least squares by successive null-space
/// projections): for users who want to compare. Arguments and results as
/// `solve_velocity`.
#[guarded]
#[pyfunction]
#[pyo3(signature = (robot, q, tasks, targets, damping = None, return_cost = None))]
pub fn solve_velocity_reference<'py>(
    py: Python<'py>,
    robot: &Bound<'py, PyRobot>,
    q: &Bound<'py, PyAny>,
    tasks: &Bound<'py, PyAny>,
    targets: &Bound<'py, PyAny>,
    damping: Option<&Bound<'py, PyAny>>,
    return_cost: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let wanted = return_cost.map_or(Ok(Wanted::Nothing), Wanted::read)?;
    let r = robot.get();
    let p = Problem::read(r, q, tasks, targets, damping)?;
    let sol = py
        .detach(|| {
            let mut specs = p.specs();
            for (i, s) in specs.iter_mut().enumerate() {
                s.task
                    .set_velocity(p.targets[i].values())
                    .map_err(|source| {
                        Error::Model(dpik::ModelError::Task {
                            index: i,
                            link: s.link.clone(),
                            source,
                        })
                    })?;
            }
            let mu = p.damping.resolve(r.structure.dof())?;
            if let Some(mu) = mu.iter().find(|m| !(m.is_finite() && **m >= 0.0)) {
                return Err(Error::Value {
                    what: "damping μ, finite and >= 0",
                    value: *mu,
                });
            }
            Ok(oracle::solve(&r.structure, &p.q, &specs, &mu)?)
        })
        .map_err(to_py)?;
    answer(py, sol.qdot.as_slice().to_vec(), &sol.costs, wanted)
}
