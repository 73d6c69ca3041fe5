//! The coupled paths of relative tasks (ALGORITHM.md §9), found from the
//! network when an executor is built: for each relative task the PCU of its
//! deepest common ancestor `c` and the PCUs of the paths from there to `a`
//! and to `b`. (The runtime tells each PCU's wiring its part in them.)

use crate::error::{Error, Result};
use crate::structure::{Network, Structure};
use crate::tasks::TaskSpec;

/// One relative task's coupled paths.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Coupling {
    /// The task's index, as given.
    pub task: usize,
    /// The PCU of the common ancestor `c`.
    pub meet: usize,
    /// The a-path: the PCU of `a` first, up to the one below `c` (empty
    /// where `c` is `a`).
    pub a: Vec<usize>,
    /// The b-path, the same way from `b` (empty where `c` is `b`).
    pub b: Vec<usize>,
}

impl Coupling {
    /// True if `c` is `a` (no a-path).
    pub fn meet_is_a(&self) -> bool {
        self.a.is_empty()
    }

    /// True if `c` is `b` (no b-path).
    pub fn meet_is_b(&self) -> bool {
        self.b.is_empty()
    }

    /// Every PCU of the task's paths, `c` included.
    pub fn pcus(&self) -> impl Iterator<Item = usize> + '_ {
        core::iter::once(self.meet)
            .chain(self.a.iter().copied())
            .chain(self.b.iter().copied())
    }
}

/// The coupled paths of every relative task of `tasks`, in their order;
/// refuses two whose paths share a PCU, naming both.
pub fn find(s: &Structure, tasks: &[TaskSpec], network: &Network) -> Result<Vec<Coupling>> {
    let chain = |mut node: usize| {
        let mut out = vec![node];
        while let Some(p) = network.nodes[node].parent {
            out.push(p);
            node = p;
        }
        out
    };
    let mut found: Vec<Coupling> = Vec::new();
    for (i, spec) in tasks.iter().enumerate() {
        let Some(b_body) = spec.partner_body(s)? else {
            continue;
        };
        let (a_body, _) = spec.on_body(i, s)?;
        let (ca, cb) = (chain(network.owner[a_body]), chain(network.owner[b_body]));
        // The first PCU of a's chain that is also on b's: the owner of the
        // deepest common ancestor body.
        let Some((ka, meet)) = ca.iter().enumerate().find(|(_, n)| cb.contains(n)) else {
            continue; // Both chains end at the root.
        };
        let kb = cb.iter().position(|n| n == meet).unwrap_or(cb.len());
        let c = Coupling {
            task: i,
            meet: *meet,
            a: ca[..ka].to_vec(),
            b: cb[..kb].to_vec(),
        };
        for other in &found {
            if let Some(pcu) = c.pcus().find(|n| other.pcus().any(|m| m == *n)) {
                return Err(Error::RelativeOverlap {
                    first: other.task,
                    first_links: tasks[other.task].label(),
                    second: i,
                    second_links: spec.label(),
                    pcu: network.nodes[pcu].name.clone(),
                });
            }
        }
        found.push(c);
    }
    Ok(found)
}
