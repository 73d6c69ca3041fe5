//! One tick, side by side in one run: the sequential DP tick (forward
//! kinematics + up pass + down pass) and the best centralized route from the
//! same state (forward kinematics + stacked Jacobian + Cholesky of the smaller
//! normal system), the forward kinematics alone, which both pay, and the
//! DP's floor: its forward kinematics, eliminations and policies alone
//! ([`Floor`]).
//! `scripts/bench` runs this and prints the README table. Each case is also
//! written to `target/bench-cases/NAME.case` (its URDF, tasks, θ̄, q, μ and
//! the q̇ dpik computes), which `benches/pinocchio` times Pinocchio's C++
//! step on. `tick/talos_relative` is Talos with its grippers' pose task
//! relative to each other (ALGORITHM.md §9) and both feet's, beside
//! `tick/talos_4ee` (the same links, every task absolute), against the
//! oracle's dense solve of the same rows. `tick/priorities_{talos,panda}` are
//! the same tasks at one, two and three priority levels (ALGORITHM.md §10)
//! beside the centralized cascade of those levels.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use dpik::oracle::Centralized;
use dpik::Form;
mod common;

use common::{chain, chain_urdf, pose, robot, robot_path};
use dpik::prelude::*;
use std::hint::black_box;
use std::time::Duration;

/// The floor under the DP tick: the same forward kinematics, task
/// quadratics, eliminations (ALGORITHM.md §3) and policies (§4), from the
/// same `dpik-core` functions, in flat loops over the joints with nothing
/// else — no messages, no PCUs, no limits, no checks, no executor. What the
/// product tick costs beyond this is what its structure adds.
struct Floor {
    joints: Vec<(dpik::JointModel, usize)>,
    /// Per task: its body, the link's offset in it, the task.
    tasks: Vec<(usize, Pose, Task)>,
    mu: Vec<f64>,
    q: Vec<f64>,
    poses: Vec<Pose>,
    screws: Vec<dpik::Screw>,
    costs: Vec<dpik::Quadratic>,
    /// Per body: whether its cost holds anything yet this tick (a body's
    /// first child moves its cost in, the others add; nothing is zeroed).
    held: Vec<bool>,
    policies: Vec<dpik::Policy>,
    twists: Vec<Twist>,
    qdot: Vec<f64>,
}

impl Floor {
    fn new(s: &Structure, tasks: &[TaskSpec], mu: &[f64], q: &[f64]) -> Floor {
        let n = s.dof();
        Floor {
            joints: s
                .joints()
                .iter()
                .map(|j| (j.model, j.parent_body))
                .collect(),
            tasks: tasks
                .iter()
                .map(|t| {
                    let link = s.link(&t.link).expect("link");
                    (link.body, link.offset, t.task)
                })
                .collect(),
            mu: mu.to_vec(),
            q: q.to_vec(),
            poses: vec![Pose::identity(); n + 1],
            screws: vec![dpik::Screw::ZERO; n],
            costs: vec![dpik::Quadratic::ZERO; n + 1],
            held: vec![false; n + 1],
            policies: vec![dpik::Policy::STILL; n],
            twists: vec![Twist::zeros(); n + 1],
            qdot: vec![0.0; n],
        }
    }

    /// One closed-loop tick of `dt` s; returns the optimal cost.
    fn tick(&mut self, dt: f64) -> f64 {
        for (j, (model, parent)) in self.joints.iter().enumerate() {
            let frame = model.joint_frame(&self.poses[*parent]);
            self.screws[j] = model.screw(&frame);
            self.poses[j + 1] = model.link_pose(&frame, self.q[j]);
        }
        self.held.fill(false);
        for (body, offset, task) in &mut self.tasks {
            if !self.held[*body] {
                self.costs[*body] = dpik::Quadratic::ZERO;
                self.held[*body] = true;
            }
            let pose = self.poses[*body] * *offset;
            task.add_quadratic(&pose, &mut self.costs[*body]);
        }
        for (j, (_, parent)) in self.joints.iter().enumerate().rev() {
            if !self.held[j + 1] {
                // Nothing downstream: the policy is k = 0, k0 = 0.
                self.policies[j] = dpik::Policy::STILL;
                continue;
            }
            let (up, down) = self.costs.split_at_mut(j + 1);
            let cost = &mut down[0];
            self.policies[j] = cost.eliminate(&self.screws[j], self.mu[j]).expect("finite");
            if self.held[*parent] {
                up[*parent].add(cost);
            } else {
                up[*parent] = *cost;
                self.held[*parent] = true;
            }
        }
        for (j, (_, parent)) in self.joints.iter().enumerate() {
            let v = self.twists[*parent];
            let qdot = self.policies[j].apply(&v);
            self.twists[j + 1] = v + self.screws[j].twist() * qdot;
            self.q[j] += qdot * dt;
            self.qdot[j] = qdot;
        }
        if self.held[0] {
            self.costs[0].gamma
        } else {
            0.0
        }
    }
}

/// The real robots of the benches: name, URDF under the robots' folder,
/// tasks.
fn robots() -> [(&'static str, &'static str, Vec<TaskSpec>); 4] {
    let position = |links: &[&str]| {
        links
            .iter()
            .map(|l| TaskSpec::new(*l, Task::of(TaskKind::Position)))
            .collect::<Vec<_>>()
    };
    [
        (
            "panda",
            "panda_description/urdf/panda.urdf",
            pose(&["panda_hand_tcp"]),
        ),
        (
            "ur5",
            "ur_description/urdf/ur5_robot.urdf",
            pose(&["tool0"]),
        ),
        (
            "talos_4ee",
            "talos_data/robots/talos_reduced.urdf",
            pose(&[
                "gripper_left_base_link",
                "gripper_right_base_link",
                "left_sole_link",
                "right_sole_link",
            ]),
        ),
        (
            "allegro_4tips",
            "allegro_hand_description/urdf/allegro_right_hand.urdf",
            position(&[
                "link_3.0_tip",
                "link_7.0_tip",
                "link_11.0_tip",
                "link_15.0_tip",
            ]),
        ),
    ]
}

/// Each case: its name, robot, tasks and the URDF file it comes from.
fn cases() -> Vec<(String, Structure, Vec<TaskSpec>, std::path::PathBuf)> {
    let load = robot;
    let robots = robots();
    let mut out: Vec<_> = robots
        .into_iter()
        .map(|(name, path, tasks)| (name.to_string(), load(path), tasks, robot_path(path)))
        .collect();
    let dir = case_dir();
    for n in [7usize, 100, 1000, 100_000] {
        let s = chain(n);
        let tip = format!("l{n}");
        let file = dir.join(format!("chain_{n}.urdf"));
        std::fs::write(&file, chain_urdf(n)).expect("the chain's URDF is written");
        out.push((format!("chain_{n}"), s, pose(&[tip.as_str()]), file));
    }
    out
}

/// Where the cases are written for `benches/pinocchio`.
fn case_dir() -> std::path::PathBuf {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-cases");
    std::fs::create_dir_all(&dir).expect("target/bench-cases is made");
    dir
}

/// Writes case `name` for `benches/pinocchio`: its URDF, each task's link,
/// kind and θ̄, each joint's name, q and μ, and the q̇ dpik computes there.
fn write_case(
    name: &str,
    urdf: &std::path::Path,
    s: &Structure,
    tasks: &[TaskSpec],
    thetas: &[Vec<f64>],
    q: &[f64],
    mu: &[f64],
) {
    let mut exec = Sequential::new(s, tasks, &Damping::PerJoint(mu.to_vec())).expect("executor");
    exec.set_positions(q).expect("q");
    exec.tick(0.0).expect("tick");
    let numbers = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:e}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut text = format!("urdf {}\n", urdf.display());
    for (t, theta) in tasks.iter().zip(thetas) {
        let kind = match t.task.rows() {
            6 => "pose",
            _ if t.task.selection().row(0)[3] != 0.0 => "position",
            _ => "orientation",
        };
        text += &format!("task {} {kind}\ntheta {}\n", t.link, numbers(theta));
    }
    for (j, joint) in s.joints().iter().enumerate() {
        text += &format!("joint {} {:e} {:e}\n", joint.name, q[j], mu[j]);
    }
    text += &format!("qdot {}\n", numbers(&exec.velocities()));
    std::fs::write(case_dir().join(format!("{name}.case")), text).expect("the case is written");
}

fn tick(c: &mut Criterion) {
    for (name, s, mut tasks, urdf) in cases() {
        let thetas = velocity_targets(&mut tasks);
        let q = bench_q(&s);
        let mu = vec![1e-4; s.dof()];
        // Pinocchio's model data for the 1000-joint chain took more than the
        // VM's 24 GiB (the OOM killer ended it): its side stops at 100.
        if s.dof() <= 100 {
            write_case(&name, &urdf, &s, &tasks, &thetas, &q, &mu);
        }
        let mut exec =
            Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).expect("executor");
        exec.set_positions(&q).expect("q");
        // The same tick with its messages in square-root form (ALGORITHM.md
        // §3a), the form a network takes where some μ_i is below
        // Form::SQUARE_ROOT_BELOW.
        let mut root_form =
            Sequential::with_form(&s, &tasks, &Damping::PerJoint(mu.clone()), Form::SquareRoot)
                .expect("executor");
        root_form.set_positions(&q).expect("q");
        let mut central = Centralized::new(&s, &tasks, &mu).expect("centralized");
        let mut floor = Floor::new(&s, &tasks, &mu, &q);
        // The floor computes the tick's q̇ (within its limits, the same).
        let (a, b) = (floor.tick(0.0), exec.tick(0.0).expect("tick").gamma);
        let dq = exec
            .velocities()
            .iter()
            .zip(&floor.qdot)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        assert!(
            (a - b).abs() <= 1e-9 * b.abs() && dq <= 1e-9,
            "{name}: the floor's γ {a} and q̇ differ from the tick's ({b}, {dq:e})"
        );
        let mut g = c.benchmark_group(format!("tick/{name}"));
        if s.dof() >= 1000 {
            g.sample_size(20);
        }
        g.warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        dp_routes(&mut g, s.dof(), &mut exec, &mut root_form);
        g.bench_function(BenchmarkId::new("centralized_cholesky", s.dof()), |b| {
            b.iter(|| black_box(central.step(black_box(&q)).expect("positive definite")[0]))
        });
        g.bench_function(BenchmarkId::new("dp_floor", s.dof()), |b| {
            b.iter(|| black_box(floor.tick(1e-9)))
        });
        // The floor both routes share: the frames alone.
        g.bench_function(BenchmarkId::new("forward_kinematics", s.dof()), |b| {
            b.iter(|| central.forward_kinematics(black_box(&q)))
        });
        g.finish();
    }
}

/// Each task's velocity target `θ̄` (rows 0.1, 0.2, …, sign alternating by
/// task), set and returned.
fn velocity_targets(tasks: &mut [TaskSpec]) -> Vec<Vec<f64>> {
    let mut thetas = Vec::new();
    for (i, t) in tasks.iter_mut().enumerate() {
        let theta: Vec<f64> = (0..t.task.rows())
            .map(|r| 0.1 * (r as f64 + 1.0) * if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        t.task.set_velocity(&theta).expect("θ̄");
        thetas.push(theta);
    }
    thetas
}

/// The configuration every case is timed at: neutral, moved by up to 0.2.
fn bench_q(s: &Structure) -> Vec<f64> {
    (s.neutral().iter().enumerate())
        .map(|(i, x)| x + 0.1 * ((i % 5) as f64 - 2.0))
        .collect()
}

/// The DP tick's two routes into `g`: a closed-loop tick (q advances by
/// q̇ dt, so the down pass recomputes every pose — the forward kinematics
/// of the next tick; a PCU whose q and parent pose did not change would
/// skip it — and dt = 1e-9 s keeps the configuration where it is: it
/// drifts by about 1e-3 over a run), in the information and the
/// square-root form.
fn dp_routes(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    dof: usize,
    exec: &mut Sequential,
    root_form: &mut Sequential,
) {
    g.bench_function(BenchmarkId::new("dp_sequential", dof), |b| {
        b.iter(|| black_box(exec.tick(1e-9).expect("tick").gamma))
    });
    g.bench_function(BenchmarkId::new("dp_square_root", dof), |b| {
        b.iter(|| black_box(root_form.tick(1e-9).expect("tick").gamma))
    });
}

/// Talos, its left gripper's pose relative to the right one's and both
/// feet's pose: the 12-dim coupled messages on both arms, the 6-dim ones
/// elsewhere; against the oracle's dense solve of the same rows
/// `H X(p) (J_a − J_b)` (ALGORITHM.md §7, §9).
fn relative(c: &mut Criterion) {
    let s = robot("talos_data/robots/talos_reduced.urdf");
    let mut tasks = vec![TaskSpec::relative(
        "gripper_left_base_link",
        "gripper_right_base_link",
        Task::of(TaskKind::Pose),
    )];
    tasks.extend(pose(&["left_sole_link", "right_sole_link"]));
    velocity_targets(&mut tasks);
    let q = bench_q(&s);
    let mu = vec![1e-4; s.dof()];
    let damping = Damping::PerJoint(mu.clone());
    let mut exec = Sequential::new(&s, &tasks, &damping).expect("executor");
    exec.set_positions(&q).expect("q");
    let mut root_form =
        Sequential::with_form(&s, &tasks, &damping, Form::SquareRoot).expect("executor");
    root_form.set_positions(&q).expect("q");
    // The tick is the oracle's optimum (the tests hold it to 1e-9).
    let gamma = exec.tick(0.0).expect("tick").gamma;
    let cost = dpik::oracle::solve(&s, &q, &tasks, &mu)
        .expect("oracle")
        .cost;
    assert!(
        (gamma - cost).abs() <= 1e-9 * cost.abs(),
        "γ {gamma}, oracle {cost}"
    );
    let mut g = c.benchmark_group("tick/talos_relative");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    dp_routes(&mut g, s.dof(), &mut exec, &mut root_form);
    g.bench_function(BenchmarkId::new("oracle_dense", s.dof()), |b| {
        b.iter(|| {
            black_box(
                dpik::oracle::solve(&s, black_box(&q), &tasks, &mu)
                    .expect("oracle")
                    .cost,
            )
        })
    });
    g.finish();
}

/// Strict priorities (ALGORITHM.md §10): the same tasks at one, two and
/// three levels, the DP tick in square-root form (the form of every
/// hierarchy) beside the centralized cascade of the same levels
/// ([`dpik::oracle::Cascade`]: stacked rows, successive null-space
/// projections by dense QR). Talos: feet, hands, head; Panda: the hand's
/// position, its orientation, the elbow's position.
/// A task of a priorities case: its link, its kind, and its level when the
/// case has one, two and three levels.
type Leveled = (&'static str, TaskKind, [u32; 3]);

fn priorities(c: &mut Criterion) {
    let talos: [Leveled; 5] = [
        ("left_sole_link", TaskKind::Pose, [1, 1, 1]),
        ("right_sole_link", TaskKind::Pose, [1, 1, 1]),
        ("gripper_left_base_link", TaskKind::Pose, [1, 2, 2]),
        ("gripper_right_base_link", TaskKind::Pose, [1, 2, 2]),
        ("head_2_link", TaskKind::Orientation, [1, 2, 3]),
    ];
    let panda: [Leveled; 3] = [
        ("panda_hand_tcp", TaskKind::Position, [1, 1, 1]),
        ("panda_hand_tcp", TaskKind::Orientation, [1, 2, 2]),
        ("panda_link4", TaskKind::Position, [1, 1, 3]),
    ];
    let robots: [(&str, &str, &[Leveled]); 2] = [
        ("talos", "talos_data/robots/talos_reduced.urdf", &talos),
        ("panda", "panda_description/urdf/panda.urdf", &panda),
    ];
    for (name, path, spec) in robots {
        let s = robot(path);
        let q = bench_q(&s);
        let mu = vec![1e-4; s.dof()];
        let damping = Damping::PerJoint(mu.clone());
        let mut g = c.benchmark_group(format!("tick/priorities_{name}"));
        g.warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        for levels in 1..=3usize {
            let mut tasks: Vec<TaskSpec> = (spec.iter())
                .map(|(link, kind, at)| {
                    let task = Task::of(*kind)
                        .with_priority(at[levels - 1])
                        .expect("a level");
                    TaskSpec::new(*link, task)
                })
                .collect();
            velocity_targets(&mut tasks);
            let mut exec =
                Sequential::with_form(&s, &tasks, &damping, Form::SquareRoot).expect("executor");
            exec.set_positions(&q).expect("q");
            let mut cascade = dpik::oracle::Cascade::new(&s, &tasks, &mu).expect("cascade");
            // Both are the oracle's optimum (the tests hold them to 1e-9).
            exec.tick(0.0).expect("tick");
            let want = dpik::oracle::solve(&s, &q, &tasks, &mu).expect("oracle");
            let err = |v: &[f64]| {
                (v.iter().zip(want.qdot.iter())).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            };
            let (e_dp, e_c) = (err(&exec.velocities()), err(cascade.step(&q)));
            assert!(
                e_dp < 1e-7 && e_c < 1e-7,
                "{name}, {levels} levels: {e_dp:e}, {e_c:e}"
            );
            let id = |route: &str| BenchmarkId::new(format!("{route}_{levels}_levels"), s.dof());
            g.bench_function(id("dp_square_root"), |b| {
                b.iter(|| black_box(exec.tick(1e-9).expect("tick").gamma))
            });
            g.bench_function(id("centralized_cascade"), |b| {
                b.iter(|| black_box(cascade.step(black_box(&q))[0]))
            });
        }
        g.finish();
    }
}

/// The collision geometry's share of a constrained tick, beside the
/// unconstrained DP tick it would join: Panda (its SRDF's 20 self-collision
/// pairs and a table) and Talos (883 pairs), every pair's distance within
/// the damper's influence distance, and the damper's rows (one per contact
/// manifold point, with their point Jacobians).
fn collision(c: &mut Criterion) {
    use dpik::model::collision::{Damper, Geometry, Scene, Solid};
    let robots = [
        (
            "panda",
            "panda_description/urdf/panda.urdf",
            "panda_description/srdf/panda.srdf",
            "panda_hand_tcp",
        ),
        (
            "talos",
            "talos_data/robots/talos_reduced.urdf",
            "talos_data/srdf/talos.srdf",
            "gripper_left_base_link",
        ),
    ];
    for (name, urdf, srdf, link) in robots {
        let s = robot(urdf);
        let q = bench_q(&s);
        let mut scene = Scene::new();
        let table = Pose::from_parts(
            nalgebra::Translation3::new(0.5, 0.0, 0.3),
            nalgebra::Rotation3::identity(),
        );
        scene
            .add(
                "table",
                Solid::Box {
                    size: [0.6, 1.0, 0.04],
                },
                table,
            )
            .expect("table");
        let g = Geometry::from_structure(&s)
            .and_then(|g| g.without_srdf_file(robot_path(srdf)))
            .expect("geometry")
            .with_scene(scene);
        let damper = Damper::default();
        let mut tasks = vec![TaskSpec::new(link, Task::of(TaskKind::Pose))];
        velocity_targets(&mut tasks);
        let mut exec = Sequential::new(&s, &tasks, &Damping::Uniform(1e-4)).expect("executor");
        exec.set_positions(&q).expect("q");
        let mut grp = c.benchmark_group(format!("collision/{name}"));
        grp.warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        let n = g.pairs().len() + g.scene().obstacles().len();
        grp.bench_function(BenchmarkId::new("dp_tick_unconstrained", s.dof()), |b| {
            b.iter(|| black_box(exec.tick(1e-9).expect("tick").gamma))
        });
        grp.bench_function(BenchmarkId::new("proximities", n), |b| {
            b.iter(|| {
                black_box(
                    g.proximities(&s, black_box(&q), damper.influence)
                        .expect("q")
                        .len(),
                )
            })
        });
        grp.bench_function(BenchmarkId::new("damper_rows", n), |b| {
            b.iter(|| black_box(g.damper_rows(&s, black_box(&q), &damper).expect("q").len()))
        });
        grp.finish();
    }
}

/// The tick under exact joint bounds (ALGORITHM.md §12) on Panda (its
/// hand's pose) and Talos (grippers and soles), in one run: the same tasks
/// on the robot with every limit removed (one up and one down pass), with
/// its URDF limits at the tick bench's targets (a sweep and its reduction
/// more, some joints held: printed), and asked for 30 times the speed (more
/// joints at their speed limits), beside the centralized QP of that last
/// problem (`dpik::model::qp`: Clarabel, its active set then solved
/// exactly). dt = 1e-9 s keeps the configuration where it is, so the
/// bounds are the joints' speed limits (and a range the configuration is
/// outside of: Panda's fingers).
fn bounds(c: &mut Criterion) {
    use dpik::model::qp::{self, Constraints};
    let robots = robots()
        .into_iter()
        .filter(|r| ["panda", "talos_4ee"].contains(&r.0));
    let dt = 1e-9;
    for (name, path, mut tasks) in robots {
        let s = robot(path);
        let q = bench_q(&s);
        let mu = vec![1e-4; s.dof()];
        let damping = Damping::PerJoint(mu.clone());
        velocity_targets(&mut tasks);
        let mut fast = tasks.clone();
        for t in &mut fast {
            let theta: Vec<f64> = (0..t.task.rows()).map(|r| 3.0 * (r as f64 + 1.0)).collect();
            t.task.set_velocity(&theta).expect("θ̄");
        }
        let mut free = s.clone();
        for name in s.joint_names() {
            free.set_limits(name, dpik::Limits::NONE)
                .expect("no limits");
        }
        let exec = |s: &Structure, tasks: &[TaskSpec]| {
            let mut e = Sequential::new(s, tasks, &damping).expect("executor");
            e.set_positions(&q).expect("q");
            e
        };
        let (mut unbounded, mut within, mut binding) =
            (exec(&free, &tasks), exec(&s, &tasks), exec(&s, &fast));
        let mut c_box = Constraints::free(s.dof());
        for (j, joint) in s.joints().iter().enumerate() {
            (c_box.lower[j], c_box.upper[j]) = joint.limits.velocity_bounds(q[j], dt);
        }
        // Cold, a robot with many joints at their limits may take more
        // than a tick's sweeps (the working set then carries over).
        let first = binding.tick(dt).expect("tick").clone();
        let mut report = first.clone();
        for _ in 0..10 {
            if !report.sweeps_exhausted {
                break;
            }
            report = binding.tick(dt).expect("tick").clone();
        }
        assert!(!report.sweeps_exhausted, "{name}: out of sweeps");
        // The QP of the tick that closed, at the positions it started from.
        let at = |x: &[f64], v: &[f64], dt: f64| -> Vec<f64> {
            x.iter().zip(v).map(|(x, v)| x - v * dt).collect()
        };
        let start = at(&binding.positions(), &binding.velocities(), dt);
        let mut c_start = Constraints::free(s.dof());
        for (j, joint) in s.joints().iter().enumerate() {
            (c_start.lower[j], c_start.upper[j]) = joint.limits.velocity_bounds(start[j], dt);
        }
        let want = qp::solve(&s, &start, &fast, &mu, &c_start).expect("qp");
        let e = binding
            .velocities()
            .iter()
            .zip(want.qdot.iter())
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            e <= 1e-9 * (1.0 + want.qdot.amax()),
            "{name}: {e:e} from the QP"
        );
        let held = report.at_bound.len();
        assert!(held >= 2, "{name}: {held} joints at their bounds");
        println!(
            "bounds/{name}: {held} joints at their speed limits, {} sweeps cold{}; then {} a tick",
            first.sweeps,
            if first.sweeps_exhausted {
                " (ran out)"
            } else {
                ""
            },
            binding.tick(dt).expect("tick").sweeps
        );
        let mut g = c.benchmark_group(format!("bounds/{name}"));
        g.warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        g.bench_function(BenchmarkId::new("dp_unbounded", s.dof()), |b| {
            b.iter(|| black_box(unbounded.tick(dt).expect("tick").gamma))
        });
        let held_within = within.tick(dt).expect("tick").at_bound.len();
        println!("bounds/{name}: {held_within} joints held at the bench's targets");
        g.bench_function(BenchmarkId::new("dp_urdf_limits", held_within), |b| {
            b.iter(|| black_box(within.tick(dt).expect("tick").gamma))
        });
        g.bench_function(BenchmarkId::new("dp_urdf_limits_30x_speed", held), |b| {
            b.iter(|| black_box(binding.tick(dt).expect("tick").gamma))
        });
        g.bench_function(BenchmarkId::new("centralized_qp_clarabel", held), |b| {
            b.iter(|| {
                black_box(
                    qp::solve(&s, black_box(&q), &fast, &mu, &c_box)
                        .expect("qp")
                        .cost,
                )
            })
        });
        g.finish();
    }
}

/// The tick that keeps Panda off a box (ALGORITHM.md §12,
/// `Sequential::keeping_clear`): its hand driven along a line into the box
/// at 1 kHz (the URDF's limits) until rows work, then ticks of dt = 1e-9 s
/// there (the configuration, the rows and their bounds stay) — each tick
/// computing every link's rows from its pose and running its sweeps —
/// beside the same tick without the box and the centralized QP of the same
/// rows and bounds (`dpik::model::qp`: Clarabel, its active set solved
/// exactly; the rows given, not their computation).
fn rows(c: &mut Criterion) {
    use dpik::model::collision::{Damper, Geometry, Scene, Solid};
    use dpik::model::qp::{self, Constraints};
    let s = robot("panda_description/urdf/panda.urdf");
    let hand = "panda_hand_tcp";
    let q0 = s.neutral();
    let start = s.link_pose(&q0, hand).expect("hand").translation.vector;
    let goal = start + nalgebra::Vector3::new(0.0, 0.5, 0.0);
    let mid = (start + goal) / 2.0;
    let mut scene = Scene::new();
    let at = Pose::from_parts(
        nalgebra::Translation3::from(mid),
        nalgebra::Rotation3::identity(),
    );
    let solid = Solid::Box {
        size: [0.1, 0.06, 0.1],
    };
    scene.add("box", solid, at).expect("box");
    let g = (Geometry::from_structure(&s).and_then(|g| g.with_pairs(&[])))
        .expect("geometry")
        .with_scene(scene);
    let mu = vec![1e-4; s.dof()];
    let damping = Damping::PerJoint(mu.clone());
    let task = || Task::new(Selection::of(TaskKind::Position), Pose::identity()).expect("task");
    let tasks = [TaskSpec::new(hand, task())];
    let mut exec =
        Sequential::keeping_clear(&s, &tasks, &damping, g, Damper::default()).expect("executor");
    let mut v = nalgebra::Vector3::zeros();
    for tick in 0..1200 {
        let t = (f64::from(tick) * 1e-3 / 2.5).min(1.0);
        let p = s
            .link_pose(&exec.positions(), hand)
            .expect("hand")
            .translation
            .vector;
        v = (start + (goal - start) * t - p) * 5.0;
        exec.set_velocity_target(0, v.as_slice()).expect("θ̄");
        exec.tick(1e-3).expect("tick");
    }
    let dt = 1e-9;
    let report = exec.tick(dt).expect("tick").clone();
    assert!(report.rows.working > 0, "no row works: {:?}", report.rows);
    let q = exec.positions();
    let mut c_qp = Constraints::free(s.dof());
    for (j, joint) in s.joints().iter().enumerate() {
        (c_qp.lower[j], c_qp.upper[j]) = joint.limits.velocity_bounds(q[j], dt);
    }
    c_qp.rows = (exec.collision_rows().into_iter())
        .map(|(l, r, _)| {
            let j = s.jacobian_at_point(&q, &s.links()[l].name, &nalgebra::Vector3::zeros());
            let c = nalgebra::DVector::from_column_slice(r.c.as_slice());
            qp::Row {
                a: j.expect("J").transpose() * c,
                b: r.b,
            }
        })
        .collect();
    let mut spec = TaskSpec::new(hand, task());
    spec.task.set_velocity(v.as_slice()).expect("θ̄");
    let specs = [spec];
    let want = qp::solve(&s, &q, &specs, &mu, &c_qp).expect("qp");
    let e = (exec.velocities().iter().zip(want.qdot.iter()))
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(e <= 1e-8 * (1.0 + want.qdot.amax()), "{e:e} from the QP");
    let mut free = Sequential::new(&s, &specs, &damping).expect("executor");
    free.set_positions(&q).expect("q");
    println!(
        "rows/panda_box: {} pairs near, {} rows given, {} working, {} sweeps a tick",
        report.rows.pairs_near, report.rows.rows, report.rows.working, report.sweeps
    );
    let mut grp = c.benchmark_group("rows/panda_box");
    grp.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    let n = report.rows.working;
    grp.bench_function(BenchmarkId::new("dp_no_box", 0), |b| {
        b.iter(|| black_box(free.tick(dt).expect("tick").gamma))
    });
    grp.bench_function(BenchmarkId::new("dp_keeping_clear", n), |b| {
        b.iter(|| black_box(exec.tick(dt).expect("tick").gamma))
    });
    grp.bench_function(BenchmarkId::new("centralized_qp_clarabel", n), |b| {
        b.iter(|| {
            black_box(
                qp::solve(&s, black_box(&q), &specs, &mu, &c_qp)
                    .expect("qp")
                    .cost,
            )
        })
    });
    grp.finish();
}

criterion_group!(benches, tick, relative, priorities, collision, bounds, rows);
criterion_main!(benches);
