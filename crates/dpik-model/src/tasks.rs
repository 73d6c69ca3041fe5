//! Tasks as the user names them: a link name and a core [`Task`], and for a
//! relative task the other link.

use crate::error::{Error, Result};
use crate::structure::{Network, Structure};
use dpik_core::{Gains, Pose, Task, TaskKind};

/// A task on a link, by name (any link, also one behind fixed joints). The
/// task's tool frame is in that link's frame.
#[derive(Clone, Debug)]
pub struct TaskSpec {
    /// The link (`a`, for a relative task).
    pub link: String,
    /// The task.
    pub task: Task,
    /// For a relative task (ALGORITHM.md §9), the other link `b`: the task
    /// then acts on the twist of its tool point relative to `b`, and a pose
    /// reference is the tool's pose in `b`'s link frame.
    pub relative_to: Option<String>,
    /// For a relative task: hold the relative pose of the first tick, with
    /// gain [`TaskSpec::RIGID_GAIN`] (a closed chain, [`TaskSpec::rigid`]);
    /// the task's own reference is then not used.
    pub hold: bool,
}

impl TaskSpec {
    /// The weight of a rigid hold ([`TaskSpec::rigid`]) on each of its six
    /// rows: 100 against the weight 1 of the other tasks unless told.
    /// Where the hold and another task conflict (a target the closed chain
    /// cannot reach), the hold then takes about 1/101 of the conflict's
    /// residual, so the grip gives ~1% of the miss while the reach takes the
    /// rest; the spread of weights (1e2) stays far from the 1e12 at which
    /// [`dpik_core::RANK_TOLERANCE`] would read a joint as unable to move.
    pub const RIGID_WEIGHT: f64 = 100.0;

    /// The gain of a rigid hold's feedback (1/s): that of the closed loop
    /// unless told (50/s, the runtime's `ControlLoop::DEFAULT`).
    pub const RIGID_GAIN: f64 = 50.0;

    /// A task on `link`.
    pub fn new(link: impl Into<String>, task: Task) -> TaskSpec {
        TaskSpec {
            link: link.into(),
            task,
            relative_to: None,
            hold: false,
        }
    }

    /// A relative task (ALGORITHM.md §9): `task` on `link_a`'s tool, acting
    /// on its twist relative to `link_b`, `H X(p) (V_a − V_b)`.
    pub fn relative(link_a: impl Into<String>, link_b: impl Into<String>, task: Task) -> TaskSpec {
        TaskSpec {
            link: link_a.into(),
            task,
            relative_to: Some(link_b.into()),
            hold: false,
        }
    }

    /// The links it names: its own and, for a relative task, the other.
    pub fn links(&self) -> impl Iterator<Item = &str> {
        core::iter::once(self.link.as_str()).chain(self.relative_to.as_deref())
    }

    /// Its link, or a relative task's two as `a <-> b`.
    pub fn label(&self) -> String {
        self.links().collect::<Vec<_>>().join(" <-> ")
    }

    /// A closed chain: `link_a` keeps the pose relative to `link_b` it has at
    /// the first tick (`H = I₆`, `θ̄ = K e` on the relative pose error),
    /// with weight [`TaskSpec::RIGID_WEIGHT`] and gain
    /// [`TaskSpec::RIGID_GAIN`] — "both hands hold the box".
    pub fn rigid(link_a: impl Into<String>, link_b: impl Into<String>) -> TaskSpec {
        let mut spec = TaskSpec::relative(link_a, link_b, Task::of(TaskKind::Pose));
        // Fixed, valid constants: the builder's checks cannot fail on them.
        if let Ok(t) = spec.task.with_weight(TaskSpec::RIGID_WEIGHT) {
            spec.task = t;
        }
        spec.hold = true;
        spec
    }

    /// The body the task sits on, and the task with its tool moved into that
    /// body's frame (the link's fixed offset folded in); a relative task's
    /// frame on `b` is `b`'s link frame in its body's frame.
    pub fn on_body(&self, index: usize, s: &Structure) -> Result<(usize, Task)> {
        let link = s.link(&self.link)?;
        let tool: Pose = link.offset * self.task.tool();
        let refuse = |source| Error::Task {
            index,
            link: self.link.clone(),
            source,
        };
        let mut task = self.task.with_tool(tool).map_err(refuse)?;
        if let Some(b) = &self.relative_to {
            let other = s.link(b)?;
            if other.body == link.body {
                return Err(Error::RelativeToItself {
                    index,
                    link: self.link.clone(),
                    other: b.clone(),
                });
            }
            task = task.relative_to(other.offset).map_err(refuse)?;
            if self.hold {
                let gains = Gains::uniform(TaskSpec::RIGID_GAIN).map_err(refuse)?;
                task = task.holding(gains).map_err(refuse)?;
            }
        }
        Ok((link.body, task))
    }

    /// A relative task's other body.
    pub fn partner_body(&self, s: &Structure) -> Result<Option<usize>> {
        match &self.relative_to {
            Some(b) => Ok(Some(s.link(b)?.body)),
            None => Ok(None),
        }
    }
}

/// The priority levels of a network of `tasks` (ALGORITHM.md §10): the
/// lowest level (the largest number) any of them is at, 1 without tasks.
pub fn levels(tasks: &[TaskSpec]) -> usize {
    tasks
        .iter()
        .map(|t| t.task.priority() as usize)
        .max()
        .unwrap_or(1)
}

/// For each task of `tasks` (in the order given), the PCU of `network` that
/// owns its body and the task's slot among that PCU's tasks.
pub fn slots(
    tasks: &[TaskSpec],
    structure: &Structure,
    network: &Network,
) -> Result<Vec<(usize, usize)>> {
    let mut count = vec![0usize; network.nodes.len()];
    tasks
        .iter()
        .enumerate()
        .map(|(i, spec)| {
            let (body, _) = spec.on_body(i, structure)?;
            let node = network.owner[body];
            count[node] += 1;
            Ok((node, count[node] - 1))
        })
        .collect()
}
