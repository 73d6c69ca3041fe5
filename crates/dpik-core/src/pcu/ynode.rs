//! The Y node: a link with two or more child joints.

use super::{accept, accept_up, advance, gather, task_mut};
use crate::error::Error;
use crate::kinematics::Pose;
use crate::message::{Down, PcuId, Up};
use crate::quadratic::Form;
use crate::screw::Twist;
use crate::task::Task;
use alloc::vec::Vec;

/// A Y node (ALGORITHM.md §5): a link with k ≥ 2 child joints, one upstream
/// port, k downstream ports. It sums its children's quadratics and its tasks'
/// (§3) and forwards the same down message to every child (§4).
#[derive(Clone, Debug)]
pub struct YNode {
    id: PcuId,
    form: Form,
    tasks: Vec<Task>,
    tick: u64,
    pose: Pose,
    twist: Twist,
}

impl YNode {
    /// A Y node from its local parameters: address and the tasks on its link.
    pub fn new(id: PcuId, tasks: Vec<Task>) -> YNode {
        YNode {
            id,
            form: Form::Information,
            tasks,
            tick: 0,
            pose: Pose::identity(),
            twist: Twist::zeros(),
        }
    }

    /// The form of the costs it passes up (the network's; information unless set).
    pub fn with_form(mut self, form: Form) -> YNode {
        self.form = form;
        self
    }

    /// **Up** pass, in place: on entry `msg` is the first child's message;
    /// the other children's costs, in the order given, and the link's
    /// tasks are added to it: `P = Σ P_k, r = Σ r_k, γ = Σ γ_k`
    /// (ALGORITHM.md §3), or the factors merged (§3a). On exit it is the
    /// message for the parent.
    #[inline]
    pub fn up<'a>(&mut self, msg: &mut Up, others: impl IntoIterator<Item = &'a Up>) {
        let tick = self.tick + 1;
        let mut status = accept_up(self.id, tick, self.form, msg, true);
        if !status.is_fault() {
            status = gather(
                self.id,
                tick,
                self.form,
                &mut self.tasks,
                &self.pose,
                others,
                msg,
            );
        }
        if status.is_fault() {
            *msg = Up::fault(tick, status);
        }
    }

    /// **Down** pass: keeps the link's pose and twist; `msg`, the parent's
    /// message, is then forwarded to every child, unchanged unless the Y node
    /// raises a fault.
    #[inline]
    pub fn down(&mut self, msg: &mut Down) {
        if msg.status.is_pose_only() {
            self.tick = msg.tick;
            self.pose = msg.pose();
            return;
        }
        self.tick += 1;
        let status = accept(self.id, self.tick, msg);
        if status.is_fault() {
            self.twist = Twist::zeros();
            *msg = Down::new(self.tick, status, 0.0, &self.pose, &self.twist);
            return;
        }
        self.twist = msg.twist;
        self.pose = msg.pose();
        advance(&mut self.tasks, msg.dt);
    }

    /// The form of the costs it passes up.
    pub fn form(&self) -> Form {
        self.form
    }

    /// The last tick whose down pass reached the PCU.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The PCU's address.
    pub fn id(&self) -> PcuId {
        self.id
    }

    /// The link's world pose.
    pub fn pose(&self) -> &Pose {
        &self.pose
    }

    /// The link's spatial twist of the last tick.
    pub fn twist(&self) -> &Twist {
        &self.twist
    }

    /// The tasks on the link.
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// One task on the link, to change its reference.
    pub fn task_mut(&mut self, index: usize) -> Result<&mut Task, Error> {
        task_mut(&mut self.tasks, index)
    }
}
