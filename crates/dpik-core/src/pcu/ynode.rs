//! The Y node: a link with two or more child joints.

use super::coupled::{self, Meet, PathEnd};
use super::{accept, accept_up, advance, gather, task_mut};
use crate::error::Error;
use crate::kinematics::Pose;
use crate::message::{Coupled, Down, PcuId, Up};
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
    /// As the common ancestor of a relative task: what the down pass needs.
    meet: Meet,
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
            meet: Meet::default(),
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

    /// **Up** on a relative task's coupled path (ALGORITHM.md §9 steps 1 and
    /// 3), in place: `wide` is the on-path child's coupled message
    /// (`Through`), the coupling message (at `b`) or anything (at `a`);
    /// `others` the other children's up messages. On exit `wide` is the
    /// coupled message for the parent, the body's costs added in its first
    /// slot (see `open_path` of `pcu/coupled.rs`).
    pub fn up_path<'a>(
        &mut self,
        wide: &mut Coupled,
        end: PathEnd,
        others: impl IntoIterator<Item = &'a Up>,
    ) {
        let tick = self.tick + 1;
        let status = coupled::open_path(
            self.id,
            tick,
            self.form,
            &mut self.tasks,
            &self.pose,
            others,
            wide,
            end,
        );
        if status.is_fault() {
            *wide = Coupled::fault(tick, status);
        }
    }

    /// The coupling pass through a b-path Y node (ALGORITHM.md §9 step 2).
    pub fn pass_coupling(&mut self, wide: &mut Coupled) {
        coupled::pass_coupling(self.id, self.tick + 1, self.form, wide);
    }

    /// As the common ancestor `c` of a relative task, opening (ALGORITHM.md
    /// §9 step 2): `wide` becomes the coupling message.
    pub fn meet_open(&mut self, wide: &mut Coupled, is_a: bool) {
        let tick = self.tick + 1;
        coupled::open(
            self.id,
            tick,
            self.form,
            &mut self.tasks,
            &self.pose,
            wide,
            is_a,
        );
    }

    /// As the common ancestor, closing (ALGORITHM.md §9 step 3): on entry
    /// `msg` is the first off-path child's message or an empty one; the
    /// other off-path children, the link's tasks and the collapse of `wide`
    /// are added; on exit it is the message for the parent.
    pub fn meet_close<'a>(
        &mut self,
        msg: &mut Up,
        others: impl IntoIterator<Item = &'a Up>,
        wide: &Coupled,
        is_b: bool,
    ) {
        let tick = self.tick + 1;
        let mut status = accept_up(self.id, tick, self.form, msg, true);
        if !status.is_fault() {
            status = coupled::close(
                self.id,
                tick,
                self.form,
                &mut self.tasks,
                &self.pose,
                others,
                wide,
                is_b,
                msg,
                &mut self.meet,
            );
        }
        if status.is_fault() {
            *msg = Up::fault(tick, status);
        }
    }

    /// After its down step, the common ancestor's coupled messages for the
    /// a-path and the b-path (ALGORITHM.md §9 step 4).
    pub fn meet_sides(&self, msg: &Down) -> (Coupled, Coupled) {
        coupled::sides(&self.meet, self.tick, msg.status, &self.twist)
    }

    /// **Down** on a coupled path: as [`YNode::down`]; at `a`, the relative
    /// task learns `b`'s pose from `side`, which goes on to the on-path child.
    pub fn down_path(&mut self, msg: &mut Down, side: &Coupled, end: PathEnd) {
        if !msg.status.is_pose_only() {
            let status = coupled::receive_side(
                self.id,
                self.tick + 1,
                side,
                &mut self.tasks,
                &self.pose,
                end,
            );
            if status.is_fault() && !msg.status.is_fault() {
                msg.status = status;
            }
        }
        self.down(msg);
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
