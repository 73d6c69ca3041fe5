//! The PCUs of a structure as both executors build them: each from its local
//! parameters only ([`Spec`], [`Pcus`]), and the names and indices that the
//! executor keeps beside them to answer the user ([`Layout`]: which PCU and
//! slot hold each task, which PCU each joint is).

use crate::error::{Error, Result};
use dpik_core::{Form, Params, Pcu, Pose, Task, Twist};
use dpik_model::structure::{Network, PcuKind, Structure};
use dpik_model::TaskSpec;
use dpik_model::{Damping, Error as ModelError};

/// Every PCU of a network, by network index (the root is PCU 0), each
/// built from its local parameters only.
pub(crate) struct Pcus(pub Vec<Pcu>);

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
        let specs = Spec::of(structure, tasks, damping, form, network)?;
        specs
            .into_iter()
            .map(Spec::build)
            .collect::<Result<_>>()
            .map(Pcus)
    }

    /// The root.
    pub fn root(&self) -> &Pcu {
        &self.0[0]
    }

    /// The root.
    pub fn root_mut(&mut self) -> &mut Pcu {
        &mut self.0[0]
    }

    /// Task `slot` of PCU `node`.
    pub fn task_mut(
        &mut self,
        node: usize,
        slot: usize,
    ) -> core::result::Result<&mut Task, dpik_core::Error> {
        self.0
            .get_mut(node)
            .ok_or(dpik_core::Error::WrongPcu)?
            .task_mut(slot)
    }

    /// Task `slot` of PCU `node`, with its body's world pose and twist.
    pub fn task(&self, node: usize, slot: usize) -> Option<(&Task, Pose, Twist)> {
        let p = self.0.get(node)?;
        Some((p.tasks().get(slot)?, *p.pose(), *p.twist()))
    }
}

/// One PCU's local parameters as a runtime hands them to wherever it runs
/// (a worker process is given its part's), with its name for errors.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub(crate) struct Spec {
    /// The PCU's name in the network (its joint's, for a joint PCU).
    pub name: String,
    /// What it is built from.
    pub params: Params,
}

impl Spec {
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
    ) -> Result<Vec<Spec>> {
        let mu = damping.resolve(structure.dof())?;
        let mut per_node: Vec<Vec<Task>> = vec![Vec::new(); network.nodes.len()];
        for (i, spec) in tasks.iter().enumerate() {
            let (body, task) = spec.on_body(i, structure)?;
            per_node[network.owner[body]].push(task);
        }
        let q0 = structure.neutral();
        let levels = dpik_model::tasks::levels(tasks);
        // Several levels: the square-root form (dpik_core::levels).
        let form = match form {
            Some(Form::Information) if levels > 1 => {
                return Err(Error::InformationForm { levels });
            }
            Some(form) => form,
            None if levels > 1 => Form::SquareRoot,
            None => Form::for_damping(mu.iter().copied()),
        };
        let specs: Vec<Spec> = network
            .nodes
            .iter()
            .zip(per_node)
            .map(|(node, tasks)| {
                let id = node.id;
                let params = match node.kind {
                    PcuKind::Root => Params::Root {
                        id,
                        form,
                        levels,
                        tasks,
                    },
                    PcuKind::YNode { .. } => Params::YNode {
                        id,
                        form,
                        levels,
                        tasks,
                    },
                    PcuKind::Joint { joint } => {
                        let j = &structure.joints()[joint];
                        Params::Joint {
                            id,
                            form,
                            levels,
                            model: j.model,
                            limits: j.limits,
                            damping: mu[joint],
                            q: q0[joint],
                            tasks,
                        }
                    }
                };
                Spec {
                    name: node.name.clone(),
                    params,
                }
            })
            .collect();
        for s in &specs {
            s.clone().build()?;
        }
        Ok(specs)
    }

    /// The PCU; a joint's refusal names the joint.
    pub fn build(self) -> Result<Pcu> {
        let Spec { name, params } = self;
        params.build().map_err(|source| {
            Error::Model(ModelError::Joint {
                joint: name,
                source,
            })
        })
    }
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
            task_slot: dpik_model::tasks::slots(tasks, structure, network)?,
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
            .ok_or(Error::Model(ModelError::NoSuchTask { index, count }))
    }

    /// A core refusal of task `index`, named by its link.
    pub fn task_error(&self, index: usize, source: dpik_core::Error) -> Error {
        Error::Model(ModelError::Task {
            index,
            link: self.task_links.get(index).cloned().unwrap_or_default(),
            source,
        })
    }

    /// The joint named `joint` (its index in `q`).
    pub fn joint(&self, joint: &str) -> Result<usize> {
        self.joint_names
            .iter()
            .position(|n| n == joint)
            .ok_or_else(|| {
                Error::Model(ModelError::NoSuchJoint {
                    joint: joint.to_string(),
                    known: self.joint_names.join(", "),
                })
            })
    }

    /// Degrees of freedom.
    pub fn dof(&self) -> usize {
        self.joint_node.len()
    }
}
