//! The root: the fixed base.

use super::coupled::{self, Meet};
use super::{gather, task_mut};
use crate::error::Error;
use crate::kinematics::Pose;
use crate::message::{Coupled, Down, PcuId, Status, Up};
use crate::quadratic::Form;
use crate::screw::Twist;
use crate::task::Task;
use alloc::vec::Vec;

/// The root PCU (ALGORITHM.md §5): the fixed base link, `V = 0`, its pose the
/// world frame. It closes the up pass — its `γ` is the optimal cost of the
/// tick — and opens the down pass. With several child joints it is a Y node.
#[derive(Clone, Debug)]
pub struct Root {
    id: PcuId,
    form: Form,
    tasks: Vec<Task>,
    tick: u64,
    gamma: f64,
    status: Status,
    /// As the common ancestor of a relative task: what the down pass needs.
    meet: Meet,
}

impl Root {
    /// The root from its local parameters: address and tasks on the base link.
    pub fn new(id: PcuId, tasks: Vec<Task>) -> Root {
        Root {
            id,
            form: Form::Information,
            tasks,
            tick: 0,
            gamma: 0.0,
            status: Status::OK,
            meet: Meet::default(),
        }
    }

    /// The form of the costs it receives (the network's; information unless set).
    pub fn with_form(mut self, form: Form) -> Root {
        self.form = form;
        self
    }

    /// The pose-only down message that precedes the first tick (or follows new
    /// joint positions), numbered `tick`, the last tick's number (0 before
    /// the first): every PCU it reaches counts its ticks on from there.
    pub fn pose_pass(&mut self, tick: u64) -> Down {
        self.tick = tick;
        let mut d = Down::pose_only(tick, &Pose::identity());
        // The base never moves.
        d.status = d.status.with_pose_unchanged(true);
        d
    }

    /// **Up** pass, closing: the children's costs and the base's tasks,
    /// combined in the order given. Keeps the optimal cost of the tick, the
    /// cost at `V = 0` (`γ`, ALGORITHM.md §3, or `‖z‖² + ρ`, §3a); returns the
    /// fault that came up, if any.
    #[inline]
    pub fn up<'a>(&mut self, children: impl IntoIterator<Item = &'a Up>) -> Status {
        let mut acc = Up::empty(self.tick + 1, self.form);
        let status = gather(
            self.id,
            self.tick + 1,
            self.form,
            &mut self.tasks,
            &Pose::identity(),
            children,
            &mut acc,
        );
        self.close(status, &acc)
    }

    /// Keeps the tick's optimal cost and status.
    fn close(&mut self, status: Status, acc: &Up) -> Status {
        self.gamma = if status.is_fault() {
            f64::NAN
        } else {
            acc.at_rest()
        };
        self.status = status;
        status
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
            &Pose::identity(),
            wide,
            is_a,
        );
    }

    /// **Up** pass, closing, where the root is the common ancestor of a
    /// relative task (ALGORITHM.md §9 step 3): as [`Root::up`] over the
    /// off-path children, plus the collapse of `wide`.
    pub fn meet_close<'a>(
        &mut self,
        children: impl IntoIterator<Item = &'a Up>,
        wide: &Coupled,
        is_b: bool,
    ) -> Status {
        let tick = self.tick + 1;
        let mut acc = Up::empty(tick, self.form);
        let status = coupled::close(
            self.id,
            tick,
            self.form,
            &mut self.tasks,
            &Pose::identity(),
            children,
            wide,
            is_b,
            &mut acc,
            &mut self.meet,
        );
        self.close(status, &acc)
    }

    /// After its down step, the root's coupled messages for the a-path and
    /// the b-path (ALGORITHM.md §9 step 4; `V_c = 0`).
    pub fn meet_sides(&self, msg: &Down) -> (Coupled, Coupled) {
        coupled::sides(&self.meet, self.tick, msg.status, &Twist::zeros())
    }

    /// **Down** pass, opening: `V = 0` and the world pose to every child, with
    /// the tick's period `dt` (s; 0 for a velocity-only tick). A fault from the
    /// up pass travels down, and every joint commands zero velocity.
    #[inline]
    pub fn down(&mut self, dt: f64) -> Down {
        self.tick += 1;
        super::advance(&mut self.tasks, dt);
        Down::new(
            self.tick,
            self.status.with_pose_unchanged(!self.status.is_fault()),
            dt,
            &Pose::identity(),
            &Twist::zeros(),
        )
    }

    /// Raises a fault in the root's name (for example, the runtime saw a
    /// neighbour time out): the next down pass stops every joint.
    pub fn raise(&mut self, status: Status) {
        self.status = status;
    }

    /// The optimal cost of the last up pass: residual task error plus damping.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The form of the costs it receives.
    pub fn form(&self) -> Form {
        self.form
    }

    /// The last completed tick.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The PCU's address.
    pub fn id(&self) -> PcuId {
        self.id
    }

    /// The tasks on the base link.
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// One task on the base link.
    pub fn task_mut(&mut self, index: usize) -> Result<&mut Task, Error> {
        task_mut(&mut self.tasks, index)
    }
}
