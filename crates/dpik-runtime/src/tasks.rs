//! Tasks as the user names them: a link name and a core [`Task`].

use crate::error::{Error, Result};
use crate::structure::Structure;
use dpik_core::{Pose, Task};

/// A task on a link, by name (any link, also one behind fixed joints). The
/// task's tool frame is in that link's frame.
#[derive(Clone, Debug)]
pub struct TaskSpec {
    /// The link.
    pub link: String,
    /// The task.
    pub task: Task,
}

impl TaskSpec {
    /// A task on `link`.
    pub fn new(link: impl Into<String>, task: Task) -> TaskSpec {
        TaskSpec {
            link: link.into(),
            task,
        }
    }

    /// The body the task sits on, and the task with its tool moved into that
    /// body's frame (the link's fixed offset folded in).
    pub(crate) fn on_body(&self, index: usize, s: &Structure) -> Result<(usize, Task)> {
        let link = s.link(&self.link)?;
        let tool: Pose = link.offset * self.task.tool();
        let task = self.task.with_tool(tool).map_err(|source| Error::Task {
            index,
            link: self.link.clone(),
            source,
        })?;
        Ok((link.body, task))
    }
}
