//! The PCUs of a structure as both executors build them: each from its local
//! parameters only ([`Pcus`]), and the names and indices that the executor
//! keeps beside them to answer the user ([`Layout`]: which PCU and slot hold
//! each task, which PCU each joint is).

use crate::error::{Error, Result};
use crate::structure::{Network, PcuKind, Structure};
use crate::tasks::TaskSpec;
use dpik_core::{
    Coupled, Down, Form, JointModel, JointPcu, Limits, PathEnd, PcuId, Pose, Root, Status, Task,
    Twist, Up, YNode,
};

/// Per-joint damping μ (ALGORITHM.md §2).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Damping {
    /// The same μ ≥ 0 on every joint.
    Uniform(f64),
    /// One μ ≥ 0 per joint, in the order of `q`.
    PerJoint(Vec<f64>),
}

impl Damping {
    /// The damping the CLI and the Python bindings use unless told: μ = 1e-6
    /// on every joint. Small enough that a reachable target's tick is the
    /// undamped optimum to about 1e-6 relative, large enough that a joint
    /// at a singularity commands a bounded velocity.
    pub const DEFAULT_MU: f64 = 1e-6;

    /// μ of every joint, checked for length.
    pub fn resolve(&self, dof: usize) -> Result<Vec<f64>> {
        match self {
            Damping::Uniform(mu) => Ok(vec![*mu; dof]),
            Damping::PerJoint(v) if v.len() == dof => Ok(v.clone()),
            Damping::PerJoint(v) => Err(Error::Dimension {
                what: "damping",
                expected: dof,
                got: v.len(),
            }),
        }
    }
}

impl Default for Damping {
    fn default() -> Damping {
        Damping::Uniform(Damping::DEFAULT_MU)
    }
}

/// A PCU other than the root.
// Joint PCUs are nearly all of them: boxing the large variant would only add
// an indirection to the hot loop.
#[allow(clippy::large_enum_variant)]
pub(crate) enum Unit {
    Joint(JointPcu),
    Y(YNode),
}

impl Unit {
    /// The tasks it owns, in slot order.
    pub fn tasks(&self) -> &[Task] {
        match self {
            Unit::Joint(j) => j.tasks(),
            Unit::Y(y) => y.tasks(),
        }
    }

    /// Task `slot`.
    pub fn task_mut(&mut self, slot: usize) -> core::result::Result<&mut Task, dpik_core::Error> {
        match self {
            Unit::Joint(j) => j.task_mut(slot),
            Unit::Y(y) => y.task_mut(slot),
        }
    }

    /// The world pose of its link (the body its tasks sit on).
    pub fn pose(&self) -> &Pose {
        match self {
            Unit::Joint(j) => j.pose(),
            Unit::Y(y) => y.pose(),
        }
    }

    /// The spatial twist of its link in the last tick.
    pub fn twist(&self) -> &Twist {
        match self {
            Unit::Joint(j) => j.twist(),
            Unit::Y(y) => y.twist(),
        }
    }

    /// The last tick it took part in.
    pub fn tick(&self) -> u64 {
        match self {
            Unit::Joint(j) => j.tick(),
            Unit::Y(y) => y.tick(),
        }
    }

    /// Its joint, for a joint PCU.
    pub fn joint(&self) -> Option<&JointPcu> {
        match self {
            Unit::Joint(j) => Some(j),
            Unit::Y(_) => None,
        }
    }

    /// Its joint, for a joint PCU.
    pub fn joint_mut(&mut self) -> Option<&mut JointPcu> {
        match self {
            Unit::Joint(j) => Some(j),
            Unit::Y(_) => None,
        }
    }

    /// The down pass through it: the policy, the joint's motion, the new
    /// pose; `msg` becomes what it sends its children.
    pub fn down(&mut self, msg: &mut Down) {
        match self {
            Unit::Joint(j) => j.down(msg),
            Unit::Y(y) => y.down(msg),
        }
    }

    /// The down pass on a relative task's coupled path (ALGORITHM.md §9).
    pub fn down_path(&mut self, msg: &mut Down, side: &Coupled, end: PathEnd) {
        match self {
            Unit::Joint(j) => j.down_path(msg, side, end),
            Unit::Y(y) => y.down_path(msg, side, end),
        }
    }

    /// Up at a PCU of a coupled path (ALGORITHM.md §9 steps 1, 3): `wide`
    /// holds what [`JointPcu::up_path`] takes at `end`; `off`: the off-path
    /// children's up messages, in port order.
    pub fn up_path<'a>(
        &mut self,
        wide: &mut Coupled,
        end: PathEnd,
        mut off: impl Iterator<Item = &'a Up>,
    ) {
        match self {
            Unit::Joint(j) => j.up_path(wide, end, off.next()),
            Unit::Y(y) => y.up_path(wide, end, off),
        }
    }

    /// As a relative task's common ancestor, closing (ALGORITHM.md §9 step
    /// 3): its up message, from the off-path children's (`off`, in port
    /// order), its tasks and the collapse of `wide`.
    pub fn meet_close<'a>(
        &mut self,
        mut off: impl Iterator<Item = &'a Up>,
        wide: &Coupled,
        is_b: bool,
    ) -> Up {
        let first = off.next();
        match self {
            Unit::Joint(j) => {
                let mut up = first.copied().unwrap_or(Up::fault(0, Status::OK));
                j.meet_close(&mut up, first.is_some(), wide, is_b);
                up
            }
            Unit::Y(y) => {
                // With no off-path child, the zero cost of this tick.
                let mut up = first
                    .copied()
                    .unwrap_or_else(|| Up::empty(y.tick() + 1, y.form()));
                y.meet_close(&mut up, off, wide, is_b);
                up
            }
        }
    }

    /// The coupling pass through a b-path PCU (ALGORITHM.md §9 step 2).
    pub fn pass_coupling(&mut self, wide: &mut Coupled) {
        match self {
            Unit::Joint(j) => j.pass_coupling(wide),
            Unit::Y(y) => y.pass_coupling(wide),
        }
    }

    /// As a relative task's common ancestor, opening (ALGORITHM.md §9 step 2).
    pub fn meet_open(&mut self, wide: &mut Coupled, is_a: bool) {
        match self {
            Unit::Joint(j) => j.meet_open(wide, is_a),
            Unit::Y(y) => y.meet_open(wide, is_a),
        }
    }

    /// As a relative task's common ancestor, after its down step: the
    /// coupled messages for the a-path and the b-path.
    pub fn meet_sides(&self, msg: &Down) -> (Coupled, Coupled) {
        match self {
            Unit::Joint(j) => j.meet_sides(msg),
            Unit::Y(y) => y.meet_sides(msg),
        }
    }
}

/// Every PCU of a network: the root, and the others by network index.
pub(crate) struct Pcus {
    pub root: Root,
    /// PCU `i` (≥ 1) at `units[i - 1]`.
    pub units: Vec<Unit>,
}

impl Pcus {
    /// Builds every PCU of `network` from its local parameters, with each
    /// task on the PCU that owns its body (in the order given), from the
    /// neutral configuration.
    pub fn build(
        structure: &Structure,
        tasks: &[TaskSpec],
        damping: &Damping,
        form: Option<Form>,
        network: &Network,
    ) -> Result<Pcus> {
        Pcus::from_params(Params::of(structure, tasks, damping, form, network)?)
    }

    /// The PCUs of `params` (network order: the root is the first).
    fn from_params(params: Vec<Params>) -> Result<Pcus> {
        let mut root = Root::new(PcuId(0), Vec::new());
        let mut units = Vec::with_capacity(params.len().saturating_sub(1));
        for p in params {
            match p.build()? {
                ActorPcu::Root(r) => root = r,
                ActorPcu::Unit(u) => units.push(u),
            }
        }
        Ok(Pcus { root, units })
    }

    /// PCU `i`'s unit (`None` for the root).
    pub fn unit(&self, i: usize) -> Option<&Unit> {
        i.checked_sub(1).and_then(|k| self.units.get(k))
    }

    /// PCU `i`'s unit (`None` for the root).
    pub fn unit_mut(&mut self, i: usize) -> Option<&mut Unit> {
        i.checked_sub(1).and_then(|k| self.units.get_mut(k))
    }

    /// Task `slot` of PCU `node`.
    pub fn task_mut(
        &mut self,
        node: usize,
        slot: usize,
    ) -> core::result::Result<&mut Task, dpik_core::Error> {
        match node.checked_sub(1) {
            Some(k) => self
                .units
                .get_mut(k)
                .ok_or(dpik_core::Error::WrongPcu)?
                .task_mut(slot),
            None => self.root.task_mut(slot),
        }
    }

    /// Task `slot` of PCU `node`, with its body's world pose and twist.
    pub fn task(&self, node: usize, slot: usize) -> Option<(&Task, Pose, Twist)> {
        match self.unit(node) {
            Some(u) => Some((u.tasks().get(slot)?, *u.pose(), *u.twist())),
            None => Some((
                self.root.tasks().get(slot)?,
                Pose::identity(),
                Twist::zeros(),
            )),
        }
    }
}

/// One PCU's local parameters: all it is built from, and all a worker
/// process is given of it.
// Made once per PCU at start: boxing the joint's variant would save nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub(crate) enum Params {
    /// The root, with the tasks on the base link.
    Root {
        id: PcuId,
        form: Form,
        tasks: Vec<Task>,
    },
    /// A Y node, with the tasks on its link.
    Y {
        id: PcuId,
        form: Form,
        tasks: Vec<Task>,
    },
    /// A joint PCU.
    Joint {
        id: PcuId,
        /// The network's form (ALGORITHM.md §3a).
        form: Form,
        /// Its joint's name (for errors).
        name: String,
        model: JointModel,
        limits: Limits,
        /// μ ≥ 0.
        damping: f64,
        /// Its position (rad or m).
        q: f64,
        tasks: Vec<Task>,
    },
}

impl Params {
    /// The local parameters of every PCU of `network` (network order), each
    /// task on the PCU that owns its body, from the neutral configuration,
    /// all in `form`, or unless told in the form the dampings ask for
    /// ([`Form::for_damping`]). Each joint's are checked by building it.
    pub fn of(
        structure: &Structure,
        tasks: &[TaskSpec],
        damping: &Damping,
        form: Option<Form>,
        network: &Network,
    ) -> Result<Vec<Params>> {
        let mu = damping.resolve(structure.dof())?;
        let mut per_node: Vec<Vec<Task>> = vec![Vec::new(); network.nodes.len()];
        for (i, spec) in tasks.iter().enumerate() {
            let (body, task) = spec.on_body(i, structure)?;
            per_node[network.owner[body]].push(task);
        }
        let q0 = structure.neutral();
        let form = form.unwrap_or_else(|| Form::for_damping(mu.iter().copied()));
        let params: Vec<Params> = network
            .nodes
            .iter()
            .zip(per_node)
            .map(|(node, mine)| match node.kind {
                PcuKind::Root => Params::Root {
                    id: node.id,
                    form,
                    tasks: mine,
                },
                PcuKind::YNode { .. } => Params::Y {
                    id: node.id,
                    form,
                    tasks: mine,
                },
                PcuKind::Joint { joint } => {
                    let j = &structure.joints()[joint];
                    Params::Joint {
                        id: node.id,
                        form,
                        name: j.name.clone(),
                        model: j.model,
                        limits: j.limits,
                        damping: mu[joint],
                        q: q0[joint],
                        tasks: mine,
                    }
                }
            })
            .collect();
        for p in &params {
            p.clone().build()?;
        }
        Ok(params)
    }

    /// The PCU.
    pub fn build(self) -> Result<ActorPcu> {
        Ok(match self {
            Params::Root { id, form, tasks } => {
                ActorPcu::Root(Root::new(id, tasks).with_form(form))
            }
            Params::Y { id, form, tasks } => {
                ActorPcu::Unit(Unit::Y(YNode::new(id, tasks).with_form(form)))
            }
            Params::Joint {
                id,
                form,
                name,
                model,
                limits,
                damping,
                q,
                tasks,
            } => ActorPcu::Unit(Unit::Joint(
                JointPcu::new(id, model, limits, damping, q, tasks)
                    .map_err(|source| Error::Joint {
                        joint: name,
                        source,
                    })?
                    .with_form(form),
            )),
        })
    }
}

/// One PCU, as one actor of the runtime holds it.
#[allow(clippy::large_enum_variant)]
pub(crate) enum ActorPcu {
    Root(Root),
    Unit(Unit),
}

/// The names and indices an executor keeps beside its PCUs: which PCU and
/// slot each task lives in, its link, its rows; which PCU each joint is.
#[derive(Clone, Debug)]
pub(crate) struct Layout {
    /// Per task: owning PCU and slot in it.
    pub task_slot: Vec<(usize, usize)>,
    /// Per task: the link the user named.
    pub task_links: Vec<String>,
    /// Per joint (the order of `q`): its PCU.
    pub joint_node: Vec<usize>,
    /// Per joint: its name.
    pub joint_names: Vec<String>,
}

impl Layout {
    pub fn new(structure: &Structure, tasks: &[TaskSpec], network: &Network) -> Result<Layout> {
        Ok(Layout {
            task_slot: network.task_slots(structure, tasks)?,
            task_links: tasks.iter().map(|t| t.link.clone()).collect(),
            joint_node: network.joint_nodes(structure.dof()),
            joint_names: structure
                .joint_names()
                .iter()
                .map(|s| s.to_string())
                .collect(),
        })
    }

    /// Task `index`'s PCU and slot.
    pub fn task(&self, index: usize) -> Result<(usize, usize)> {
        let count = self.task_slot.len();
        self.task_slot
            .get(index)
            .copied()
            .ok_or(Error::NoSuchTask { index, count })
    }

    /// A core refusal of task `index`, named by its link.
    pub fn task_error(&self, index: usize, source: dpik_core::Error) -> Error {
        Error::Task {
            index,
            link: self.task_links.get(index).cloned().unwrap_or_default(),
            source,
        }
    }

    /// The joint named `joint` (its index in `q`).
    pub fn joint(&self, joint: &str) -> Result<usize> {
        self.joint_names
            .iter()
            .position(|n| n == joint)
            .ok_or_else(|| Error::NoSuchJoint {
                joint: joint.to_string(),
                known: self.joint_names.join(", "),
            })
    }

    /// Degrees of freedom.
    pub fn dof(&self) -> usize {
        self.joint_node.len()
    }
}
