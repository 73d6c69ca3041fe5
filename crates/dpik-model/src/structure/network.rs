//! The PCU network of a structure (ALGORITHM.md §5): which PCUs there are and
//! how their ports are wired. This is the only place that sees the whole
//! structure; each PCU is then built from its own entry.

use super::robot::Structure;
use dpik_core::PcuId;

/// What a PCU is: the paper's three kinds (ALGORITHM.md §5), which every
/// builder of PCUs matches in full (so the enum is exhaustive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PcuKind {
    /// The fixed base (a Y node when the root link has several child joints).
    Root,
    /// A joint PCU: movable joint `joint` and the link it carries.
    Joint {
        /// Index of the joint in the structure (the order of `q`).
        joint: usize,
    },
    /// A Y node: a moving body with two or more child joints.
    YNode {
        /// The body.
        body: usize,
    },
}

/// One PCU and its ports.
#[derive(Clone, Debug)]
pub struct PcuNode {
    /// Its address.
    pub id: PcuId,
    /// A readable name: the joint's, `Y:<link>` for a Y node, the root link's.
    pub name: String,
    /// What it is.
    pub kind: PcuKind,
    /// Upstream port (None for the root).
    pub parent: Option<usize>,
    /// Downstream ports, in URDF order (the fixed order of Y-node sums).
    pub children: Vec<usize>,
}

/// The PCUs of a structure, parents before children (depth-first).
#[derive(Clone, Debug)]
pub struct Network {
    /// The PCUs; index = [`PcuId`].
    pub nodes: Vec<PcuNode>,
    /// For each body of the structure, the PCU that owns its tasks.
    pub owner: Vec<usize>,
}

impl Network {
    pub(super) fn of(s: &Structure) -> Network {
        let link_of_body = |b: usize| -> String {
            s.links()
                .iter()
                .find(|l| l.body == b)
                .map_or_else(|| format!("body{b}"), |l| l.name.clone())
        };
        let mut nodes = vec![PcuNode {
            id: PcuId(0),
            name: s.root_link().to_string(),
            kind: PcuKind::Root,
            parent: None,
            children: Vec::new(),
        }];
        let mut owner = vec![0; s.dof() + 1];
        let mut stack: Vec<(usize, usize)> =
            s.child_joints(0).iter().rev().map(|&j| (j, 0)).collect();
        let add = |nodes: &mut Vec<PcuNode>, name: String, kind: PcuKind, parent: usize| {
            let i = nodes.len();
            nodes.push(PcuNode {
                id: PcuId(i as u32),
                name,
                kind,
                parent: Some(parent),
                children: Vec::new(),
            });
            nodes[parent].children.push(i);
            i
        };
        while let Some((j, parent)) = stack.pop() {
            let node = add(
                &mut nodes,
                s.joints()[j].name.clone(),
                PcuKind::Joint { joint: j },
                parent,
            );
            let body = j + 1;
            let kids = s.child_joints(body);
            let holder = if kids.len() >= 2 {
                add(
                    &mut nodes,
                    format!("Y:{}", link_of_body(body)),
                    PcuKind::YNode { body },
                    node,
                )
            } else {
                node
            };
            owner[body] = holder;
            stack.extend(kids.iter().rev().map(|&c| (c, holder)));
        }
        Network { nodes, owner }
    }

    /// For each joint (the order of `q`), its PCU.
    pub fn joint_nodes(&self, dof: usize) -> Vec<usize> {
        let mut out = vec![0; dof];
        for (i, node) in self.nodes.iter().enumerate() {
            if let PcuKind::Joint { joint } = node.kind {
                out[joint] = i;
            }
        }
        out
    }

    /// Joint PCUs on the longest root-to-tip path: a tick takes `2 × depth` hops.
    pub fn depth(&self) -> usize {
        let mut d = vec![0usize; self.nodes.len()];
        for (i, n) in self.nodes.iter().enumerate().skip(1) {
            let up = d[n.parent.unwrap_or(0)];
            d[i] = up + usize::from(matches!(n.kind, PcuKind::Joint { .. }));
        }
        d.into_iter().max().unwrap_or(0)
    }

    /// How many PCUs of each kind: (joints, Y nodes, root).
    pub fn counts(&self) -> (usize, usize, usize) {
        let joints = self
            .nodes
            .iter()
            .filter(|n| matches!(n.kind, PcuKind::Joint { .. }))
            .count();
        let ys = self
            .nodes
            .iter()
            .filter(|n| matches!(n.kind, PcuKind::YNode { .. }))
            .count();
        (joints, ys, 1)
    }
}

impl Structure {
    /// The PCU network of this structure (ALGORITHM.md §5).
    pub fn network(&self) -> Network {
        Network::of(self)
    }
}
