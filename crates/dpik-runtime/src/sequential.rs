//! The sequential executor: the PCU network run in-process, one tick = the up
//! pass then the down pass of ALGORITHM.md §5, with the same PCU code and the
//! same messages a distributed runtime carries.
//!
//! It runs only the PCUs that can matter: a branch with no task on any of its
//! bodies and every joint within its range is *idle*. Its up message would be
//! the zero cost, exactly, and would change no bit where it is combined
//! (every quadratic is a sum that starts from +0; a factor folds nothing
//! from zero rows and is copied into an empty one), and its joints would command `q̇ = 0`
//! exactly (their policy is `k = 0, k0 = 0`), so the executor skips it and
//! its joints hold still. A joint outside its range is not idle: it moves
//! back (see [`dpik_core::Limits::velocity_bounds`]). The actor runtime runs
//! every PCU, and the two agree bit for bit.

use crate::error::{Error, Result};
use crate::motion::Drive;
use crate::units::{Layout, Pcus};
use dpik_core::levels;
use dpik_core::{
    Coupled, Down, Form, Inequality, JointPcu, Kkt, PathEnd, Pcu, Pose, PoseError, Reduction,
    Reference, RowId, Status, Task, Twist, Up, MAX_LINK_ROWS,
};
use dpik_model::collision::{Damper, Geometry, Part, Proximity};
use dpik_model::coupling::{self, Coupling};
use dpik_model::structure::{Network, Structure};
use dpik_model::Damping;
use dpik_model::Error as ModelError;
use dpik_model::TaskSpec;

/// What one PCU sent in a tick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Up messages sent (1 for every PCU but the root).
    pub up_messages: u32,
    /// Down messages sent (one per downstream port).
    pub down_messages: u32,
    /// Of the up and down messages, the coupled messages of relative tasks
    /// (ALGORITHM.md §9).
    pub coupled_messages: u32,
    /// Bytes sent.
    pub bytes: u32,
}

impl Traffic {
    /// This traffic `n` times over, added to `self`.
    fn add_times(&mut self, other: &Traffic, n: u32) {
        self.up_messages += other.up_messages * n;
        self.down_messages += other.down_messages * n;
        self.coupled_messages += other.coupled_messages * n;
        self.bytes += other.bytes * n;
    }
}

/// What one PCU sends in each kind of pass of a tick (ALGORITHM.md §5,
/// §12): an up pass of costs (with a relative task's coupling pass), a
/// down pass (a sweep's or the tick's closing one, each with its side
/// messages), a decision's (without), a sweep's reduction.
#[derive(Clone, Copy, Debug, Default)]
struct PassTraffic {
    cost: Traffic,
    down: Traffic,
    decide: Traffic,
    reduce: Traffic,
}

/// How many passes of the tree of each kind a tick ran (ALGORITHM.md §5,
/// §12).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Passes {
    /// Up passes of costs: one, and one more after each decision.
    pub cost: u32,
    /// Down passes with their side messages: the sweeps' and the closing
    /// one.
    pub down: u32,
    /// Down passes of the root's decisions (no side messages).
    pub decide: u32,
    /// Up passes of a sweep's reduction: one per sweep.
    pub reduce: u32,
}

/// What a tick did.
#[derive(Clone, Debug, Default)]
pub struct TickReport {
    /// The tick number (1 for the first).
    pub tick: u64,
    /// The root's `γ`: the optimal cost of the tick, residual task error plus
    /// damping (ALGORITHM.md §3), summed over the priority levels.
    pub gamma: f64,
    /// Each priority level's `γ_k`, level 1 first (ALGORITHM.md §10): its
    /// optimal cost, the lowest level's with the damping. One entry with
    /// one level.
    pub gammas: Vec<f64>,
    /// Where a strict priority level was near-singular (ALGORITHM.md §10):
    /// (joint index in `q`, level), sorted; empty where the tick is the
    /// exact lexicographic optimum.
    pub near_singular: Vec<(usize, u32)>,
    /// Per task, `‖θ̄ − H X(p) V‖²_W` with the twist the joints produced.
    pub task_residuals: Vec<f64>,
    /// Per PCU (network order), the messages and bytes it sent: nothing for
    /// the PCUs of an idle branch, which the executor does not run (see the
    /// module doc; the actor runtime's PCUs all send every tick).
    pub traffic: Vec<Traffic>,
    /// The sweeps of the tick's bounds (ALGORITHM.md §12): 0 where no
    /// joint was bounded (or, with dt = 0, none held at a bound).
    pub sweeps: u32,
    /// The sweeps ran out before the working set was the optimum's: the
    /// joints moved at the last feasible point (see
    /// [`Sequential::set_max_sweeps`]).
    pub sweeps_exhausted: bool,
    /// Per joint held at a bound at the end of the tick, its index in `q`.
    pub at_bound: Vec<usize>,
    /// The passes of the tree the tick ran.
    pub passes: Passes,
    /// Where the tick keeps collision rows ([`Sequential::keeping_clear`]):
    /// what they were.
    pub rows: RowCount,
}

/// A tick's collision rows (ALGORITHM.md §12).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RowCount {
    /// Link–obstacle pairs nearer than the damper's influence distance.
    pub pairs_near: usize,
    /// Their rows (a point of each pair's contact manifold each) the links
    /// were given.
    pub rows: usize,
    /// Rows in the working set at the end of the tick: held as equalities.
    pub working: usize,
    /// Rows a link had past the most it holds ([`MAX_LINK_ROWS`]), its
    /// farthest: not kept this tick.
    pub dropped: usize,
}

/// The PCU network of a structure, run in-process.
pub struct Sequential {
    network: Network,
    pcus: Pcus,
    layout: Layout,
    lanes: Lanes,
    /// Which PCUs run (see the module doc), and a buffer to recompute it.
    busy: Vec<bool>,
    scratch: Vec<bool>,
    /// Per joint (the order of `q`): outside its position range.
    outside: Vec<bool>,
    up: Vec<Up>,
    down: Vec<Down>,
    /// The relative tasks' coupled paths (ALGORITHM.md §9), each PCU's part
    /// in them, and per relative task its coupled message going up (and
    /// through the coupling pass) and down each path.
    couplings: Vec<Coupling>,
    roles: Vec<Role>,
    wide: Vec<Coupled>,
    sides: Vec<(Coupled, Coupled)>,
    /// Per task: the PCU of a relative task's other body.
    partner: Vec<Option<usize>>,
    /// The network's priority levels (ALGORITHM.md §10).
    levels: usize,
    scratch_up: Up,
    /// Per PCU, what it sends in each kind of pass.
    pass_traffic: Vec<PassTraffic>,
    /// Per PCU, its reduction of the last sweep (ALGORITHM.md §12), and
    /// where the tick keeps collision rows its rows' sums.
    reductions: Vec<Reduction>,
    kkts: Vec<Kkt>,
    /// `report.traffic` counts `report.passes` of the PCUs that run.
    traffic_counted: bool,
    report: TickReport,
    /// The collision rows it keeps, if any.
    keep: Option<Box<Keep>>,
}

/// What a sequential executor that keeps collision rows needs beside its
/// PCUs (ALGORITHM.md §12): the geometry and the damper, and per PCU whose
/// links have solids, those links and their offsets in its body. Each
/// tick it computes every such link's rows against the scene's obstacles
/// from the link's pose alone, as that link's PCU would, and gives them
/// to the PCU.
struct Keep {
    geometry: Geometry,
    damper: Damper,
    links: Vec<(usize, Vec<(usize, Pose)>)>,
    /// Buffers of a link's rows (kept across ticks): with their points,
    /// and as given.
    rows: Vec<(Proximity, Inequality)>,
    given: Vec<Inequality>,
}

/// Points of one link's contact with one obstacle nearer each other than
/// this (m), with normals within [`MERGE_ANGLE`], are one row.
const MERGE_DISTANCE: f64 = 1e-3;

/// See [`MERGE_DISTANCE`] (rad).
const MERGE_ANGLE: f64 = 1e-3;

/// Merges the rows of points of one contact that are nearly one point
/// (within [`MERGE_DISTANCE`], normals within [`MERGE_ANGLE`]) into the
/// stricter of them: two features of a contact manifold can give one
/// point twice or nearly, and two such rows, nearly dependent, would make
/// the working set's multipliers ill-conditioned (ALGORITHM.md §12: keep
/// it independent). The rate the merged row leaves out is that of the
/// points' distance, under 1 mm/s per rad/s of the link's rotation.
fn merge_near(rows: &mut Vec<(Proximity, Inequality)>) {
    let cos = MERGE_ANGLE.cos();
    let same = |(p, x): &(Proximity, Inequality), (q, y): &(Proximity, Inequality)| {
        x.key == y.key
            && p.a == q.a
            && (p.point_a - q.point_a).norm() < MERGE_DISTANCE
            && p.normal.dot(&q.normal) > cos
    };
    let mut k = 0;
    while k < rows.len() {
        if let Some(j) = (0..k).find(|&j| same(&rows[j], &rows[k])) {
            let row = rows.swap_remove(k);
            if row.1.b > rows[j].1.b {
                rows[j] = row;
            }
        } else {
            k += 1;
        }
    }
}

/// A PCU's part in a relative task's coupled paths: none, the `k`-th PCU
/// from `a` (or `b`) of task `t`'s a-path (b-path), or its common ancestor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Plain,
    A { t: usize, k: usize },
    B { t: usize, k: usize },
    Meet { t: usize },
}

impl Role {
    fn end(k: usize, end: PathEnd) -> PathEnd {
        if k == 0 {
            end
        } else {
            PathEnd::Through
        }
    }
}

impl Sequential {
    /// Builds every PCU from its local parameters, wires the ports, places
    /// each task on the PCU that owns its body, and runs the pose-only pass
    /// from the neutral configuration. The messages take the form the
    /// dampings ask for ([`Form::for_damping`]: square-root if some μ_i is
    /// below [`Form::SQUARE_ROOT_BELOW`]), and the square-root form where
    /// the tasks are at several priority levels (ALGORITHM.md §10).
    pub fn new(structure: &Structure, tasks: &[TaskSpec], damping: &Damping) -> Result<Sequential> {
        Sequential::build(structure, tasks, damping, None, None)
    }

    /// As [`Sequential::new`], keeping every link clear of the scene's
    /// obstacles by the velocity damper's rows (ALGORITHM.md §12): each
    /// tick, every link with collision solids gets the rows of its points
    /// nearer an obstacle than the damper's influence distance, computed
    /// from its own pose, and the tick is the optimum of the QP with them
    /// as inequalities (held exactly, above every task, where active) and
    /// the joints' bounds. The messages are in the square-root form, with
    /// the rows' level above the tasks'. Refused with relative tasks and
    /// with tasks at several priority levels (the rows' multipliers are
    /// derived for one level of absolute tasks), and for an invalid
    /// damper. The geometry's self-collision pairs are not kept (a
    /// link–link row is computed at the pair's common ancestor, not yet
    /// built).
    pub fn keeping_clear(
        structure: &Structure,
        tasks: &[TaskSpec],
        damping: &Damping,
        geometry: Geometry,
        damper: Damper,
    ) -> Result<Sequential> {
        let damper = damper.checked()?;
        if dpik_model::tasks::levels(tasks) > 1 {
            return Err(Error::Rows {
                reason: "tasks at several priority levels: the rows' multipliers are derived \
                         for one level of tasks (ALGORITHM.md §12)"
                    .into(),
            });
        }
        if let Some(t) = tasks.iter().find(|t| t.relative_to.is_some()) {
            return Err(Error::Rows {
                reason: format!(
                    "task on '{}' is relative: collision rows are kept with absolute tasks only",
                    t.link
                ),
            });
        }
        let network = structure.network();
        let mut by_node: Vec<(usize, Vec<(usize, Pose)>)> = Vec::new();
        for (l, link) in structure.links().iter().enumerate() {
            let node = network.owner[link.body];
            if node == 0 || geometry.colliders(l).is_empty() {
                continue;
            }
            match by_node.iter_mut().find(|(n, _)| *n == node) {
                Some((_, links)) => links.push((l, link.offset)),
                None => by_node.push((node, vec![(l, link.offset)])),
            }
        }
        let keep = Keep {
            geometry,
            damper,
            links: by_node,
            rows: Vec::new(),
            given: Vec::new(),
        };
        Sequential::build(structure, tasks, damping, None, Some(Box::new(keep)))
    }

    /// As [`Sequential::new`], with the messages in `form` whatever the
    /// dampings (ALGORITHM.md §3, §3a); [`Error::InformationForm`] for the
    /// information form with tasks at several priority levels.
    pub fn with_form(
        structure: &Structure,
        tasks: &[TaskSpec],
        damping: &Damping,
        form: Form,
    ) -> Result<Sequential> {
        Sequential::build(structure, tasks, damping, Some(form), None)
    }

    fn build(
        structure: &Structure,
        tasks: &[TaskSpec],
        damping: &Damping,
        form: Option<Form>,
        keep: Option<Box<Keep>>,
    ) -> Result<Sequential> {
        let network = structure.network();
        let mut levels = dpik_model::tasks::levels(tasks);
        // The rows' level above the tasks' needs the square-root form (the
        // rank rule of dpik_core::levels).
        let form = if keep.is_some() {
            Some(Form::SquareRoot)
        } else {
            form
        };
        let mut pcus = Pcus::build(structure, tasks, damping, form, &network)?;
        if keep.is_some() {
            levels += 1;
            for (pcu, node) in pcus.0.iter_mut().zip(&network.nodes) {
                let refused = |source| Error::Refused {
                    pcu: node.name.clone(),
                    source,
                };
                let built = pcu.clone().with_levels(levels).and_then(Pcu::with_rows);
                *pcu = built.map_err(refused)?;
            }
        }
        let layout = Layout::new(structure, tasks, &network)?;
        let n = network.nodes.len();
        let couplings = coupling::find(structure, tasks, &network)?;
        let mut roles = vec![Role::Plain; n];
        for (t, c) in couplings.iter().enumerate() {
            roles[c.meet] = Role::Meet { t };
            for (k, &i) in c.a.iter().enumerate() {
                roles[i] = Role::A { t, k };
            }
            for (k, &i) in c.b.iter().enumerate() {
                roles[i] = Role::B { t, k };
            }
        }
        let partner = tasks
            .iter()
            .map(|t| Ok(t.partner_body(structure)?.map(|b| network.owner[b])))
            .collect::<Result<Vec<_>>>()?;
        let form = pcus.root().form();
        let mut exec = Sequential {
            network,
            pcus,
            layout,
            lanes: Lanes::default(),
            busy: Vec::new(),
            scratch: Vec::new(),
            outside: Vec::new(),
            up: vec![Up::fault(0, Status::OK); n],
            down: vec![Down::pose_only(0, &Pose::identity()); n],
            wide: vec![Coupled::empty(0, form); couplings.len()],
            sides: vec![(Coupled::empty(0, form), Coupled::empty(0, form)); couplings.len()],
            couplings,
            roles,
            partner,
            levels,
            scratch_up: Up::fault(0, Status::OK),
            pass_traffic: vec![PassTraffic::default(); n],
            traffic_counted: false,
            reductions: vec![
                Reduction {
                    tick: 0,
                    status: Status::OK,
                    sweep: dpik_core::Sweep::WHOLE,
                };
                n
            ],
            kkts: if keep.is_some() {
                vec![Kkt::EMPTY; n]
            } else {
                Vec::new()
            },
            report: TickReport {
                task_residuals: vec![0.0; tasks.len()],
                traffic: vec![Traffic::default(); n],
                ..Default::default()
            },
            keep,
        };
        exec.outside = exec.joints().map(JointPcu::outside_range).collect();
        exec.plan();
        exec.pose_pass();
        Ok(exec)
    }

    /// The form of the up messages (ALGORITHM.md §3, §3a).
    pub fn form(&self) -> Form {
        self.pcus.root().form()
    }

    /// The PCU network.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Degrees of freedom.
    pub fn dof(&self) -> usize {
        self.layout.dof()
    }

    /// Sets every joint's position (rad or m, the order of `q`) and sends the
    /// new poses down (the pose-only pass).
    pub fn set_positions(&mut self, q: &[f64]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(Error::Model(ModelError::Dimension {
                what: "joint positions",
                expected: self.dof(),
                got: q.len(),
            }));
        }
        let mut replan = false;
        for (j, &x) in q.iter().enumerate() {
            let node = self.layout.joint_node[j];
            if let Some(p) = self.pcus.0.get_mut(node).and_then(Pcu::joint_mut) {
                p.set_position(x).map_err(|source| {
                    Error::Model(ModelError::Joint {
                        joint: self.layout.joint_names[j].clone(),
                        source,
                    })
                })?;
                let outside = p.outside_range();
                replan |= outside != self.outside[j];
                self.outside[j] = outside;
            }
        }
        // Which PCUs run changes only where a joint left or re-entered its range.
        if replan {
            self.plan();
        }
        self.pose_pass();
        Ok(())
    }

    /// Which PCUs run (see the module doc), how their messages lie, and what
    /// each sends per tick. Joints that stop running hold still.
    fn plan(&mut self) {
        let nodes = &self.network.nodes;
        let mut busy = core::mem::take(&mut self.scratch);
        busy.clear();
        busy.extend(self.pcus.0.iter().enumerate().map(|(i, p)| {
            i == 0 || !p.tasks().is_empty() || p.joint().is_some_and(JointPcu::outside_range)
        }));
        // A link kept clear runs: its pose is where its rows come from.
        for (node, _) in self.keep.iter().flat_map(|k| &k.links) {
            busy[*node] = true;
        }
        // Every PCU of a coupled path runs: `b` may carry no task of its own.
        for i in self.couplings.iter().flat_map(Coupling::pcus) {
            busy[i] = true;
        }
        for i in (1..nodes.len()).rev() {
            if busy[i] {
                busy[nodes[i].parent.unwrap_or(0)] = true;
            }
        }
        // The same PCUs as before (every call from a control loop that only
        // sets positions): nothing to rewire.
        if busy == self.busy {
            self.scratch = busy;
            return;
        }
        for (pcu, &runs) in self.pcus.0.iter_mut().zip(&busy) {
            if !runs {
                pcu.halt();
            }
        }
        self.lanes = Lanes::of(&self.network, &busy);
        self.traffic_counted = false;
        let (up_size, coupled_size) = (
            Up::wire_size(self.levels) as u32,
            Coupled::wire_size(self.levels) as u32,
        );
        for (i, t) in self.pass_traffic.iter_mut().enumerate() {
            let (up_c, coupling, sides) = coupled_traffic(&self.couplings, self.roles[i]);
            let sends_up = u32::from(busy[i] && i != 0);
            // A PCU of a path sends its coupled message up instead.
            let up = sends_up * u32::from(up_c == 0);
            let down = self.lanes.children[i].len() as u32;
            t.cost = Traffic {
                up_messages: up + up_c,
                down_messages: coupling,
                coupled_messages: up_c + coupling,
                bytes: up * up_size + (up_c + coupling) * coupled_size,
            };
            t.down = Traffic {
                up_messages: 0,
                down_messages: down + sides,
                coupled_messages: sides,
                bytes: down * Down::SIZE as u32 + sides * coupled_size,
            };
            t.decide = Traffic {
                down_messages: down,
                bytes: down * Down::SIZE as u32,
                ..Traffic::default()
            };
            // Every PCU's reduction goes up as an up message.
            t.reduce = Traffic {
                up_messages: sends_up,
                bytes: sends_up * up_size,
                ..Traffic::default()
            };
        }
        self.scratch = core::mem::replace(&mut self.busy, busy);
    }

    /// Every joint's position.
    pub fn positions(&self) -> Vec<f64> {
        self.joints().map(JointPcu::q).collect()
    }

    /// Every joint's velocity of the last tick.
    pub fn velocities(&self) -> Vec<f64> {
        self.joints().map(JointPcu::qdot).collect()
    }

    fn joints(&self) -> impl Iterator<Item = &JointPcu> + '_ {
        // Every joint node holds a joint PCU: both are built from the network.
        self.layout
            .joint_node
            .iter()
            .filter_map(|&n| self.pcus.0.get(n).and_then(Pcu::joint))
    }

    fn task_mut(&mut self, index: usize) -> Result<&mut Task> {
        let (node, slot) = self.layout.task(index)?;
        let count = self.layout.task_slot.len();
        self.pcus
            .task_mut(node, slot)
            .map_err(|_| Error::Model(ModelError::NoSuchTask { index, count }))
    }

    fn task_and_owner(&self, index: usize) -> Result<(&Task, Pose, Twist)> {
        let (node, slot) = self.layout.task(index)?;
        let count = self.layout.task_slot.len();
        self.pcus
            .task(node, slot)
            .ok_or(Error::Model(ModelError::NoSuchTask { index, count }))
    }

    /// Locks or frees the joint named `joint`; see [`JointPcu::set_locked`].
    pub fn set_locked(&mut self, joint: &str, locked: bool) -> Result<()> {
        let node = self.layout.joint_node[self.layout.joint(joint)?];
        if let Some(p) = self.pcus.0.get_mut(node).and_then(Pcu::joint_mut) {
            p.set_locked(locked);
        }
        Ok(())
    }

    /// Every joint commands zero velocity (between ticks).
    pub fn stop(&mut self) {
        for p in &mut self.pcus.0 {
            p.halt();
        }
    }

    /// Sets task `index`'s desired value `θ̄` (its rows; rad/s and m/s,
    /// angular-first, world axes).
    pub fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        let r = self.task_mut(index)?.set_velocity(theta);
        r.map_err(|source| self.layout.task_error(index, source))
    }

    /// Sets task `index`'s reference (a velocity, or a pose to reach or track).
    pub fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        let r = self.task_mut(index)?.set_reference(reference);
        r.map_err(|source| self.layout.task_error(index, source))
    }

    /// The world pose of task `index`'s tool frame now.
    pub fn tool_pose(&self, index: usize) -> Result<Pose> {
        let (task, body, _) = self.task_and_owner(index)?;
        Ok(task.tool_pose(&body))
    }

    /// For a pose reference: (orientation error in rad, position error in m)
    /// of task `index` now (of a relative task, relative to its other
    /// link); `None` for a velocity reference.
    pub fn pose_error(&self, index: usize) -> Result<Option<PoseError>> {
        let (task, body, _) = self.task_and_owner(index)?;
        Ok(match self.partner_pose(index) {
            Some((other, _)) => task.relative_error_norms(&body, &other),
            None => task.pose_error_norms(&body),
        })
    }

    /// For a relative task, the world pose and twist of its other body now.
    fn partner_pose(&self, index: usize) -> Option<(Pose, Twist)> {
        let node = (*self.partner.get(index)?)?;
        let p = self.pcus.0.get(node)?;
        Some((*p.pose(), *p.twist()))
    }

    /// The pose-only down pass (before the first tick, after new positions).
    fn pose_pass(&mut self) {
        let tick = self.pcus.root().tick();
        self.down_pass(Down::pose_only(tick, &Pose::identity()));
    }

    /// Root → tips: `first` is the handle's message to the root (a pose
    /// pass, or the tick's period); every running PCU transforms its
    /// parent's message in place (a fan-out copies it first).
    fn down_pass(&mut self, first: Down) -> Status {
        let w = &self.lanes;
        self.down[0] = first;
        let root = self.pcus.root_mut();
        root.down(&mut self.down[0]);
        let opened = self.down[0].status;
        if let Role::Meet { t } = self.roles[0] {
            self.sides[t] = root.meet_sides(&self.down[0]);
        }
        for &i in &w.order {
            let i = i as usize;
            let slot = w.down_slot[i] as usize;
            if slot == i {
                self.down[i] = self.down[w.down_slot[w.parent[i] as usize] as usize];
            }
            let p = &mut self.pcus.0[i];
            let msg = &mut self.down[slot];
            // A decision needs no side message (ALGORITHM.md §12).
            let role = if msg.status.is_decision() {
                Role::Plain
            } else {
                self.roles[i]
            };
            match role {
                Role::Plain => p.down(msg),
                Role::A { t, k } => p.down_path(msg, &self.sides[t].0, Role::end(k, PathEnd::A)),
                Role::B { t, k } => p.down_path(msg, &self.sides[t].1, Role::end(k, PathEnd::B)),
                Role::Meet { t } => {
                    p.down(msg);
                    self.sides[t] = p.meet_sides(msg);
                }
            }
        }
        opened
    }

    /// One tick: the up pass (tips → root), then the down pass (root → tips)
    /// that applies every policy and advances `q` by `q̇ dt` (dt in s; 0 for a
    /// velocity-only tick). Where a joint is bounded, the tick's sweeps run
    /// between them (ALGORITHM.md §12): a sweep's down pass and its
    /// reduction up, then the root's decision down and the next up pass,
    /// until the working set is the optimum's or the sweeps run out. On a
    /// fault every joint commands zero velocity and the error names the PCU
    /// that raised it.
    pub fn tick(&mut self, dt: f64) -> Result<&TickReport> {
        if self.keep.is_some() {
            self.give_rows()?;
        }
        let mut passes = Passes {
            cost: 1,
            ..Passes::default()
        };
        self.cost_pass();
        loop {
            passes.down += 1;
            let opened = self.down_pass(Down::period(dt));
            if opened.is_sweep() {
                passes.reduce += 1;
                self.reduce_pass();
            } else if opened.is_last_decision() {
                passes.decide += 1;
            } else if opened.is_decision() {
                passes.decide += 1;
                passes.cost += 1;
                self.cost_pass();
            } else {
                break;
            }
        }
        passes.down -= passes.decide;
        // The same passes as the last tick's (every tick whose working set
        // holds): the same traffic.
        let same = self.report.passes == passes && self.traffic_counted;
        self.report.passes = passes;
        self.traffic_counted = true;
        for (t, p) in (self.report.traffic.iter_mut().zip(&self.pass_traffic)).filter(|_| !same) {
            *t = Traffic::default();
            t.add_times(&p.cost, passes.cost);
            t.add_times(&p.down, passes.down);
            t.add_times(&p.decide, passes.decide);
            t.add_times(&p.reduce, passes.reduce);
        }
        let root = self.pcus.root();
        let (gamma, root_status) = root
            .root()
            .map_or((f64::NAN, Status::OK), |r| (r.gamma(), r.status()));
        self.report.tick = root.tick();
        self.report.gamma = gamma;
        self.report.gammas.clear();
        // The rows' level is no task's: the tasks' levels are reported.
        let first = usize::from(self.keep.is_some());
        if let Some(r) = root.root() {
            self.report.gammas.extend_from_slice(&r.gammas()[first..]);
            self.report.gamma = levels::total(&self.report.gammas);
            self.report.sweeps = r.sweeps();
            self.report.sweeps_exhausted = r.exhausted();
        }
        let mut held = core::mem::take(&mut self.report.at_bound);
        held.clear();
        held.extend((self.joints().enumerate()).filter_map(|(i, j)| j.at_bound().then_some(i)));
        self.report.at_bound = held;
        if let Some(keep) = &self.keep {
            self.report.rows.working = (keep.links.iter())
                .map(|(node, _)| {
                    let pcu = &self.pcus.0[*node];
                    (0..pcu.rows().len())
                        .filter(|&k| pcu.row_working(k))
                        .count()
                })
                .sum();
        }
        let mut found = core::mem::take(&mut self.report.near_singular);
        found.clear();
        if self.levels > 1 {
            for (i, j) in self.joints().enumerate() {
                found.extend(levels::listed(j.near_singular()).map(|l| (i, l)));
            }
        }
        self.report.near_singular = found;
        if let Some((kind, pcu)) = root_status.fault_kind() {
            return Err(Error::Fault {
                tick: root.tick(),
                pcu: self.network.nodes[pcu.0 as usize].name.clone(),
                kind,
            });
        }
        for t in 0..self.layout.task_slot.len() {
            let (task, _, twist) = self.task_and_owner(t)?;
            let relative = self.partner_pose(t).map_or(Twist::zeros(), |(_, v)| v);
            self.report.task_residuals[t] = task.residual(&(twist - relative));
        }
        Ok(&self.report)
    }

    /// Gives every PCU whose links have solids the rows of the tick
    /// (ALGORITHM.md §12): each link's against the scene's obstacles at
    /// its pose (its PCU's pose and the link's offset), the nearest
    /// [`MAX_LINK_ROWS`] of them; a row's key is its obstacle's index.
    fn give_rows(&mut self) -> Result<()> {
        let Some(keep) = self.keep.as_deref_mut() else {
            return Ok(());
        };
        let mut count = RowCount::default();
        for (node, links) in &keep.links {
            keep.rows.clear();
            let base = *self.pcus.0[*node].pose();
            for (link, offset) in links {
                let pose = base * *offset;
                let rows = keep.geometry.obstacle_rows(*link, &pose, &keep.damper)?;
                let mut last = None;
                for r in &rows {
                    let Part::Obstacle(o) = r.proximity.b else {
                        continue;
                    };
                    if last != Some(o) {
                        count.pairs_near += 1;
                        last = Some(o);
                    }
                    let key = u32::try_from(o).unwrap_or(u32::MAX);
                    let row = Inequality {
                        c: r.c,
                        b: r.b,
                        key,
                    };
                    keep.rows.push((r.proximity, row));
                }
            }
            merge_near(&mut keep.rows);
            if keep.rows.len() > MAX_LINK_ROWS {
                keep.rows
                    .sort_by(|a, b| a.0.distance.total_cmp(&b.0.distance));
                count.dropped += keep.rows.len() - MAX_LINK_ROWS;
                keep.rows.truncate(MAX_LINK_ROWS);
            }
            count.rows += keep.rows.len();
            keep.given.clear();
            keep.given.extend(keep.rows.iter().map(|(_, r)| *r));
            let pcu = &mut self.pcus.0[*node];
            pcu.set_rows(&keep.given).map_err(|source| Error::Refused {
                pcu: self.network.nodes[*node].name.clone(),
                source,
            })?;
        }
        self.report.rows = count;
        Ok(())
    }

    /// The collision rows the links were given for the last tick
    /// ([`Sequential::keeping_clear`]), each with a link of the body it is
    /// on (its index in [`Structure::links`]) and, where it ended the tick
    /// in the working set (held as an equality), its multiplier `λ ≥ 0`
    /// (ALGORITHM.md §12; NaN where the working rows' were not unique).
    pub fn collision_rows(&self) -> Vec<(usize, Inequality, Option<f64>)> {
        let Some(keep) = &self.keep else {
            return Vec::new();
        };
        let prices = self.pcus.root().root().map(|r| *r.row_multipliers());
        let mut out = Vec::new();
        for (node, links) in &keep.links {
            let pcu = &self.pcus.0[*node];
            let link = links.first().map_or(0, |l| l.0);
            for (k, r) in pcu.rows().iter().enumerate() {
                let id = RowId {
                    pcu: pcu.id(),
                    slot: k as u8,
                };
                let lambda = pcu
                    .row_working(k)
                    .then(|| prices.and_then(|p| p.of(id)).unwrap_or(f64::NAN));
                out.push((link, *r, lambda));
            }
        }
        out
    }

    /// An up pass of costs (ALGORITHM.md §3, §9), every running PCU, tips
    /// first, the root last.
    fn cost_pass(&mut self) {
        let w = &self.lanes;
        let mut pass = UpPass {
            pcus: &mut self.pcus,
            w,
            up: &mut self.up,
            scratch: &mut self.scratch_up,
            levels: self.levels,
        };
        for &i in w.order.iter().rev().chain(&[0]) {
            let i = i as usize;
            match self.roles[i] {
                Role::Plain => pass.plain(i),
                Role::A { t, k } => {
                    let c = &self.couplings[t];
                    let child = k.checked_sub(1).map(|j| c.a[j]);
                    pass.path(i, Role::end(k, PathEnd::A), child, &mut self.wide[t]);
                }
                // Run from their common ancestor's turn, below.
                Role::B { .. } => {}
                Role::Meet { t } => pass.meet(i, &self.couplings[t], &mut self.wide[t]),
            }
        }
    }

    /// A sweep's reduction (ALGORITHM.md §12): every running PCU, tips
    /// first, sends its subtree's up, on a coupled path too.
    fn reduce_pass(&mut self) {
        let w = &self.lanes;
        let (reductions, kkts) = (&mut self.reductions, &mut self.kkts);
        for &i in w.order.iter().rev().chain(&[0]) {
            let i = i as usize;
            let pcu = &mut self.pcus.0[i];
            let r = if kkts.is_empty() {
                pcu.reduce(w.children[i].iter().map(|&c| &reductions[c as usize]))
            } else {
                let mut kkt = Kkt::EMPTY;
                let children =
                    (w.children[i].iter()).map(|&c| (&reductions[c as usize], &kkts[c as usize]));
                let r = pcu.reduce_rows(children, &mut kkt);
                kkts[i] = kkt;
                r
            };
            reductions[i] = r;
        }
    }

    /// Sets the most sweeps a tick may run (ALGORITHM.md §12; at least 1,
    /// [`dpik_core::Root::MAX_SWEEPS`] unless set): a tick that runs out
    /// moves at the last feasible point. 0 is refused.
    pub fn set_max_sweeps(&mut self, sweeps: u32) -> Result<()> {
        let name = self.network.nodes.first().map(|n| n.name.clone());
        match self.pcus.root_mut().root_mut() {
            Some(r) => r.set_max_sweeps(sweeps).map_err(|source| Error::Refused {
                pcu: name.unwrap_or_default(),
                source,
            }),
            None => Ok(()),
        }
    }

    /// The report of the last tick.
    pub fn report(&self) -> &TickReport {
        &self.report
    }
}

impl Drive for Sequential {
    fn tick(&mut self, dt: f64) -> Result<()> {
        Sequential::tick(self, dt).map(|_| ())
    }

    fn task_errors(&self, out: &mut Vec<Option<PoseError>>) -> Result<()> {
        out.clear();
        for t in 0..self.layout.task_slot.len() {
            out.push(self.pose_error(t)?);
        }
        Ok(())
    }

    fn positions(&self) -> Vec<f64> {
        Sequential::positions(self)
    }

    fn velocities(&self) -> Vec<f64> {
        Sequential::velocities(self)
    }

    fn gamma(&self) -> f64 {
        self.report.gamma
    }

    fn gammas(&self) -> Vec<f64> {
        self.report.gammas.clone()
    }

    fn near_singular(&self) -> Vec<(usize, u32)> {
        self.report.near_singular.clone()
    }

    fn set_reference(&mut self, index: usize, reference: Reference) -> Result<()> {
        Sequential::set_reference(self, index, reference)
    }

    fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        Sequential::set_velocity_target(self, index, theta)
    }

    fn stop(&mut self) -> Result<()> {
        Sequential::stop(self);
        Ok(())
    }

    fn at_bounds(&self) -> Vec<usize> {
        self.report.at_bound.clone()
    }

    fn sweeps(&self) -> (u32, bool) {
        (self.report.sweeps, self.report.sweeps_exhausted)
    }
}

/// The up pass's view of the PCUs and their buffers.
struct UpPass<'a> {
    pcus: &'a mut Pcus,
    w: &'a Lanes,
    up: &'a mut [Up],
    /// Where a Y node gathers (its first child's message, copied level by
    /// level: the others are read beside it).
    scratch: &'a mut Up,
    levels: usize,
}

impl UpPass<'_> {
    /// A PCU on no coupled path: ALGORITHM.md §3 as usual.
    fn plain(&mut self, i: usize) {
        let w = self.w;
        // The first running child's message lies where `i`'s goes.
        let (children, slot) = (&w.children[i], w.up_slot[i] as usize);
        let p = &mut self.pcus.0[i];
        let others = children
            .iter()
            .skip(1)
            .map(|&c| w.up_slot[c as usize] as usize);
        if children.len() <= 1 {
            // A chain's message is transformed where it lies.
            p.up(&mut self.up[slot], !children.is_empty(), []);
            return;
        }
        let (msg, levels) = (&mut *self.scratch, self.levels);
        msg.copy_levels(&self.up[slot], levels);
        let up = &*self.up;
        p.up(msg, true, others.map(|k| &up[k]));
        self.up[slot].copy_levels(msg, levels);
    }

    /// A PCU of a coupled path (ALGORITHM.md §9 steps 1, 3), whose on-path
    /// child is `child` (none at an end).
    fn path(&mut self, i: usize, end: PathEnd, child: Option<usize>, wide: &mut Coupled) {
        let w = self.w;
        let up = &*self.up;
        let off = w.children[i]
            .iter()
            .map(|&c| c as usize)
            .filter(move |&c| Some(c) != child);
        self.pcus.0[i].up_path(wide, end, off.map(|c| &up[w.up_slot[c] as usize]));
    }

    /// The running children of the common ancestor `c.meet` off both paths.
    fn off_path(&self, i: usize, c: &Coupling) -> Vec<usize> {
        let on = [c.a.last().copied(), c.b.last().copied()];
        self.w.children[i]
            .iter()
            .map(|&k| k as usize)
            .filter(|k| !on.contains(&Some(*k)))
            .collect()
    }

    /// A relative task's common ancestor (ALGORITHM.md §9 steps 2, 3):
    /// opening, the coupling pass down the b-path and the b-path's up
    /// pass, closing.
    fn meet(&mut self, i: usize, c: &Coupling, wide: &mut Coupled) {
        self.pcus.0[i].meet_open(wide, c.meet_is_a());
        for &k in c.b.iter().skip(1).rev() {
            self.pcus.0[k].pass_coupling(wide);
        }
        for (k, &node) in c.b.iter().enumerate() {
            let child = k.checked_sub(1).map(|j| c.b[j]);
            self.path(node, Role::end(k, PathEnd::B), child, wide);
        }
        let off = self.off_path(i, c);
        let w = self.w;
        let up = &mut *self.up;
        // With no off-path child, its message is the zero cost of this tick.
        let mut msg = off
            .first()
            .map_or(Up::fault(0, Status::OK), |&k| up[w.up_slot[k] as usize]);
        let others = off.iter().skip(1).map(|&k| &up[w.up_slot[k] as usize]);
        self.pcus.0[i].meet_close(&mut msg, !off.is_empty(), others, wide, c.meet_is_b());
        up[w.up_slot[i] as usize] = msg;
    }
}

/// The coupled messages the PCU of role `role` sends: up in an up pass of
/// costs, down that pass's coupling pass, and the side messages of a down
/// pass.
fn coupled_traffic(couplings: &[Coupling], role: Role) -> (u32, u32, u32) {
    match role {
        Role::Plain => (0, 0, 0),
        Role::A { k, .. } => (1, 0, u32::from(k > 0)),
        Role::B { k, .. } => (1, u32::from(k > 0), u32::from(k > 0)),
        Role::Meet { t } => {
            let c = &couplings[t];
            let b = u32::from(!c.meet_is_b());
            (0, b, u32::from(!c.meet_is_a()) + b)
        }
    }
}

/// How the running PCUs' messages lie in the executor's buffers.
#[derive(Default)]
struct Lanes {
    /// The running PCUs but the root, parents before children.
    order: Vec<u32>,
    /// Each PCU's parent (0 for the root) and running children.
    parent: Vec<u32>,
    children: Vec<Vec<u32>>,
    /// Which buffer holds the message each PCU sends up, and down. A joint's
    /// message lies where its child's (up) or its parent's (down) lay: the
    /// PCUs transform messages in place, and only a fan-out copies.
    up_slot: Vec<u32>,
    down_slot: Vec<u32>,
}

impl Lanes {
    fn of(network: &Network, runs: &[bool]) -> Lanes {
        let nodes = &network.nodes;
        let n = nodes.len();
        let children: Vec<Vec<u32>> = nodes
            .iter()
            .map(|node| {
                let running = node.children.iter().filter(|&&c| runs[c]);
                running.map(|&c| c as u32).collect()
            })
            .collect();
        let mut up_slot = vec![0u32; n];
        for i in (0..n).rev() {
            up_slot[i] = children[i]
                .first()
                .map_or(i as u32, |&c| up_slot[c as usize]);
        }
        let parent: Vec<u32> = nodes.iter().map(|n| n.parent.unwrap_or(0) as u32).collect();
        let mut down_slot = vec![0u32; n];
        for i in 1..n {
            let p = parent[i] as usize;
            down_slot[i] = if children[p].len() == 1 {
                down_slot[p]
            } else {
                i as u32
            };
        }
        Lanes {
            order: (1..n).filter(|&i| runs[i]).map(|i| i as u32).collect(),
            parent,
            children,
            up_slot,
            down_slot,
        }
    }
}
