//! `dpik.Task`: a task on a link, immutable once built.

use crate::convert::{invalid, matrix, pose, pose_array, vector};
use dpik::TaskSpec;
use dpik_core::{Pose, Selection, Task as CoreTask, TaskKind};
use dpik_py_macros::guarded;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// An operational-space task on a link (ALGORITHM.md §2): the rows `H` of the
/// tool point's twist `[ω; v]` (world axes, angular first) to follow, their
/// weights, and the tool frame in the link's frame.
///
/// `kind` is "pose" (6 rows, `[ω; v]`), "position" (3 rows, `v`) or
/// "orientation" (3 rows, `ω`); `selection`, an `(m, 6)` array, overrides it
/// (any `H` with 1 ≤ m ≤ 6 rows, rank-deficient allowed). `tool` is a 4×4
/// transform in the link frame (m). `weight` is one float or `m` floats ≥ 0.
/// `priority`: its level (ALGORITHM.md §10), 1 (the highest, and every
/// task's unless told) to 4: met as well as it can be within the freedom
/// the levels above leave. A task is immutable: build a new one to change it.
#[pyclass(frozen, module = "dpik", name = "Task")]
pub struct PyTask {
    /// A process-unique identity: solvers cached by a robot are keyed by it.
    pub id: u64,
    pub spec: TaskSpec,
    kind: String,
}

#[guarded]
#[pymethods]
impl PyTask {
    #[new]
    #[pyo3(signature = (link, kind = "pose", selection = None, tool = None, weight = None, priority = 1))]
    fn new(
        link: String,
        kind: &str,
        selection: Option<&Bound<'_, PyAny>>,
        tool: Option<&Bound<'_, PyAny>>,
        weight: Option<&Bound<'_, PyAny>>,
        priority: i64,
    ) -> PyResult<PyTask> {
        PyTask::build(link, kind, selection, tool, weight, priority)
    }

    /// A relative task (ALGORITHM.md §9): the task's rows act on the twist of
    /// `link_a`'s tool point relative to `link_b`, `H X(p) (V_a − V_b)`
    /// (world axes, angular first); a pose reference is the tool's pose in
    /// `link_b`'s frame. `kind`, `selection`, `tool` (on `link_a`) and
    /// `weight`, `priority` as for `Task`. Two relative tasks whose paths
    /// (from the bodies' deepest common ancestor to each) share a joint are
    /// refused.
    #[staticmethod]
    #[pyo3(signature = (link_a, link_b, kind = "pose", selection = None, tool = None, weight = None, priority = 1))]
    fn relative(
        link_a: String,
        link_b: String,
        kind: &str,
        selection: Option<&Bound<'_, PyAny>>,
        tool: Option<&Bound<'_, PyAny>>,
        weight: Option<&Bound<'_, PyAny>>,
        priority: i64,
    ) -> PyResult<PyTask> {
        let mut t = PyTask::build(link_a, kind, selection, tool, weight, priority)?;
        t.spec.relative_to = Some(link_b);
        Ok(t)
    }

    /// A closed chain: `link_a` keeps the pose relative to `link_b` it has
    /// at the first tick ("both hands hold the box"): a relative pose task
    /// of weight 100 on its six rows, whose target is that pose, with gain
    /// 50/s. Its target is not set by the caller.
    #[staticmethod]
    fn rigid(link_a: String, link_b: String) -> PyTask {
        PyTask {
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            spec: TaskSpec::rigid(link_a, link_b),
            kind: "pose".to_string(),
        }
    }

    /// For a relative task, the other link; `None` for an absolute task.
    #[getter]
    fn relative_to(&self) -> Option<&str> {
        self.spec.relative_to.as_deref()
    }

    /// True for a closed chain (`Task.rigid`).
    #[getter]
    fn rigid_hold(&self) -> bool {
        self.spec.hold
    }

    /// Its priority level: 1 the highest.
    #[getter]
    fn priority(&self) -> u32 {
        self.spec.task.priority()
    }

    /// The link the task is on.
    #[getter]
    fn link(&self) -> &str {
        &self.spec.link
    }

    /// "pose", "position", "orientation", or "selection" when given `H`.
    #[getter]
    fn kind(&self) -> &str {
        &self.kind
    }

    /// Rows `m` of `H`: the length of the task's target.
    #[getter]
    fn rows(&self) -> usize {
        self.spec.task.rows()
    }

    /// `H`, an `(m, 6)` array (columns `[ω; v]`).
    #[getter]
    fn selection<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let sel = self.spec.task.selection();
        let rows: Vec<Vec<f64>> = (0..sel.rows())
            .map(|i| sel.row(i).iter().copied().collect())
            .collect();
        PyArray2::from_vec2(py, &rows).expect("rows of 6") // ok: each row has 6
    }

    /// The tool frame in the link frame, 4×4.
    #[getter]
    fn tool<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        pose_array(py, self.spec.task.tool())
    }

    /// The per-row weights, `(m,)`.
    #[getter]
    fn weight<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.spec.task.weights())
    }

    fn __repr__(&self) -> String {
        let w = self.spec.task.weights().to_vec();
        let uniform = w.iter().all(|x| *x == w[0]);
        let weight = if uniform {
            format!("{}", w[0])
        } else {
            format!("{w:?}")
        };
        let relative = match &self.spec.relative_to {
            Some(b) => format!(
                ", relative_to={b:?}{}",
                if self.spec.hold { ", rigid" } else { "" }
            ),
            None => String::new(),
        };
        let priority = match self.spec.task.priority() {
            1 => String::new(),
            level => format!(", priority={level}"),
        };
        format!(
            "Task(link={:?}, kind={:?}, rows={}, weight={weight}{relative}{priority})",
            self.spec.link,
            self.kind,
            self.spec.task.rows()
        )
    }
}

impl PyTask {
    fn build(
        link: String,
        kind: &str,
        selection: Option<&Bound<'_, PyAny>>,
        tool: Option<&Bound<'_, PyAny>>,
        weight: Option<&Bound<'_, PyAny>>,
        priority: i64,
    ) -> PyResult<PyTask> {
        let (sel, kind) = match selection {
            Some(s) => {
                let (m, flat) = matrix(s, "selection", None, 6)?;
                if m == 0 || m > 6 {
                    return Err(invalid(
                        "selection",
                        format!("expected 1 to 6 rows of 6, got {m} rows"),
                    ));
                }
                let rows: Vec<[f64; 6]> = flat
                    .chunks_exact(6)
                    .map(|r| <[f64; 6]>::try_from(r).expect("chunks of 6")) // ok: chunks_exact(6)
                    .collect();
                let sel = Selection::new(&rows).map_err(|e| invalid("selection", e))?;
                (sel, "selection".to_string())
            }
            None => {
                let k = match kind {
                    "pose" => TaskKind::Pose,
                    "position" => TaskKind::Position,
                    "orientation" => TaskKind::Orientation,
                    other => {
                        return Err(invalid(
                            "kind",
                            format!("unknown task kind '{other}': use \"pose\", \"position\" or \"orientation\", or give a selection"),
                        ))
                    }
                };
                (Selection::of(k), kind.to_string())
            }
        };
        let tool = match tool {
            Some(t) => pose(t, "tool")?,
            None => Pose::identity(),
        };
        let mut task = CoreTask::new(sel, tool).map_err(|e| invalid("tool", e))?;
        let m = task.rows();
        if let Some(w) = weight {
            task = match w.extract::<f64>() {
                Ok(x) => task.with_weight(x),
                Err(_) => task.with_weights(&vector(w, "weight", Some(m))?),
            }
            .map_err(|e| invalid("weight", e))?;
        }
        let level = u32::try_from(priority).unwrap_or(0);
        let task = task
            .with_priority(level)
            .map_err(|e| invalid("priority", format!("{e} (got {priority})")))?;
        Ok(PyTask {
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            spec: TaskSpec::new(link, task),
            kind,
        })
    }
}
