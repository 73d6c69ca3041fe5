//! The executors a robot keeps. Building a sequential executor costs far
//! more than a tick, so a robot keeps the executors of the last few task
//! sets it met, keyed by the tasks' identities and the damping: a control
//! loop that calls `solve_velocity` with the same tasks pays one tick (and
//! the argument conversion) per call.

use dpik::{Damping, Error, Sequential};

/// How many task sets a robot keeps an executor for.
const CACHED: usize = 4;

/// One task set's executor.
pub struct Solver {
    ids: Vec<u64>,
    damping: Damping,
    /// The executor.
    pub exec: Sequential,
}

/// The executors of a robot, most recently used first.
#[derive(Default)]
pub struct Solvers {
    cached: Vec<Solver>,
}

impl Solvers {
    /// The executor for `ids` and `damping`, built by `build` if none is cached.
    pub fn get(
        &mut self,
        ids: &[u64],
        damping: &Damping,
        build: impl FnOnce() -> Result<Sequential, Error>,
    ) -> Result<&mut Solver, Error> {
        let hit = |s: &Solver| s.ids == ids && s.damping == *damping;
        match self.cached.iter().position(hit) {
            Some(i) => self.cached[..=i].rotate_right(1),
            None => {
                let exec = build()?;
                self.cached.truncate(CACHED - 1);
                self.cached.insert(
                    0,
                    Solver {
                        ids: ids.to_vec(),
                        damping: damping.clone(),
                        exec,
                    },
                );
            }
        }
        Ok(&mut self.cached[0])
    }

    /// Forgets the most recently used executor (after it failed mid-tick).
    pub fn forget_first(&mut self) {
        if !self.cached.is_empty() {
            self.cached.remove(0);
        }
    }
}
