//! Exact joint bounds (ALGORITHM.md §12): a moving tick's `q̇` within each
//! joint's position limits over the period and its speed limit, by the
//! primal active set over sweeps of the DP, equal to the centralized QP's
//! optimum (Clarabel, its active set solved exactly and KKT-certified) on
//! random chains and trees with relative tasks, damped and undamped; a
//! start outside the limits; sweeps that run out; a velocity-only tick
//! after a bounded one.

mod common;

use common::{random_task, tree_urdf, Lcg};
use dpik::model::oracle;
use dpik::model::qp::{self, Constraints};
use dpik::{Damping, Sequential, Structure, TaskSpec};

/// A random tree with the URDF's limits (range ±3, speed 2), tasks that
/// ask for more than the speed limit allows (some relative), and a
/// configuration with some joints near a limit.
fn problem(seed: u64) -> (Structure, Vec<TaskSpec>, Vec<f64>, Vec<f64>) {
    let mut rng = Lcg(seed);
    let n = 3 + (rng.next() * 25.0) as usize;
    let (xml, links) = tree_urdf(n, seed);
    let s = Structure::from_urdf_str(&xml).unwrap();
    let pick = |rng: &mut Lcg| {
        links[1 + (rng.next() * (links.len() - 1) as f64) as usize % (links.len() - 1)].clone()
    };
    let tasks = (0..1 + (rng.next() * 3.0) as usize)
        .enumerate()
        .map(|(k, _)| {
            let a = pick(&mut rng);
            let b = pick(&mut rng);
            // One relative task at most: two may not share a PCU.
            let body = |l: &str| s.link(l).unwrap().body;
            let other = (k == 0 && rng.next() < 0.3 && body(&a) != body(&b)).then_some(b.as_str());
            let mut t = random_task(&a, other, &mut rng);
            let theta: Vec<f64> = (0..t.task.rows()).map(|_| 4.0 * rng.sym()).collect();
            t.task.set_velocity(&theta).unwrap();
            t
        })
        .collect();
    // Odd seeds leave some joints undamped (then q̇ need not be unique:
    // only the cost is).
    let mu = (0..s.dof())
        .map(|_| {
            if seed % 2 == 1 && rng.next() < 0.3 {
                0.0
            } else {
                1e-4 + 1e-3 * rng.next()
            }
        })
        .collect();
    let q = (0..s.dof())
        .map(|_| {
            let x = rng.sym();
            if rng.next() < 0.2 {
                3.0 * x.signum() - 0.01 * x
            } else {
                2.5 * x
            }
        })
        .collect();
    (s, tasks, mu, q)
}

/// Each joint's bounds over `dt` at `q` (ALGORITHM.md §12).
fn bounds(s: &Structure, q: &[f64], dt: f64) -> Constraints {
    let mut c = Constraints::free(s.dof());
    for (j, joint) in s.joints().iter().enumerate() {
        (c.lower[j], c.upper[j]) = joint.limits.velocity_bounds(q[j], dt);
    }
    c
}

#[test]
fn a_bounded_tick_is_the_qp_optimum_on_random_trees() {
    let (mut binding, mut worst, mut sweeps, mut most) = (0, 0.0f64, 0u32, 0u32);
    for seed in 0..200 {
        let (s, tasks, mu, q) = problem(seed);
        let dt = [0.001, 0.01, 0.1][seed as usize % 3];
        let c = bounds(&s, &q, dt);
        let want = qp::solve(&s, &q, &tasks, &mu, &c).unwrap();
        assert!(want.kkt < 1e-9, "seed {seed}: the QP's KKT {:e}", want.kkt);
        let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
        exec.set_positions(&q).unwrap();
        let report = exec.tick(dt).unwrap().clone();
        assert!(!report.sweeps_exhausted, "seed {seed}");
        let got = exec.velocities();
        let scale = 1.0 + want.qdot.amax();
        let cost: f64 = oracle::costs_at(&s, &q, &tasks, &mu, &got)
            .unwrap()
            .iter()
            .sum();
        let ec = (cost - want.cost) / (1.0 + want.cost);
        assert!(
            ec < 1e-9,
            "seed {seed}: cost {cost} against {} ({} sweeps)",
            want.cost,
            report.sweeps
        );
        let e = if seed % 2 == 0 {
            got.iter()
                .zip(want.qdot.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
                / scale
        } else {
            ec.abs()
        };
        assert!(e < 1e-9, "seed {seed}: {e:e} ({} sweeps)", report.sweeps);
        for (j, x) in got.iter().enumerate() {
            assert!(
                c.lower[j] <= *x && *x <= c.upper[j],
                "seed {seed}: joint {j} {x} outside"
            );
        }
        let active: Vec<usize> = (want.active.iter().enumerate())
            .filter_map(|(j, a)| a.map(|_| j))
            .collect();
        // Held joints are at a bound of the QP's; the QP may meet a bound
        // with a zero multiplier that the sweeps leave free.
        for j in &report.at_bound {
            assert!(
                (got[*j] - c.lower[*j]).abs() <= 1e-12 * scale
                    || (got[*j] - c.upper[*j]).abs() <= 1e-12 * scale,
                "seed {seed}: joint {j} reported held at {}",
                got[*j]
            );
        }
        binding += usize::from(!active.is_empty());
        worst = worst.max(e);
        sweeps += report.sweeps;
        most = most.max(report.sweeps);
    }
    assert!(
        binding > 100,
        "only {binding} of 200 problems had a binding bound"
    );
    println!(
        "200 random trees: {binding} with binding bounds, worst {worst:.1e} of max |q̇|, \
         sweeps mean {:.2} (cold), max {most}",
        f64::from(sweeps) / 200.0
    );
}

/// A trajectory of ticks (targets and positions moving a little each
/// tick): each tick is the QP's optimum, warm-started from the last
/// tick's working set, and q stays within its range.
#[test]
fn warm_started_ticks_stay_exact_and_within_the_range() {
    let (mut ticks, mut sweeps, mut most) = (0u32, 0u32, 0u32);
    for seed in 0..20 {
        let (s, tasks, mu, q0) = problem(1000 + 2 * seed);
        let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
        let q0: Vec<f64> = q0.iter().map(|x| x.clamp(-2.9, 2.9)).collect();
        exec.set_positions(&q0).unwrap();
        let dt = 0.01;
        for _ in 0..40 {
            let q = exec.positions();
            let want = qp::solve(&s, &q, &tasks, &mu, &bounds(&s, &q, dt)).unwrap();
            let report = exec.tick(dt).unwrap().clone();
            let got = exec.velocities();
            let e = common::rel(&got, want.qdot.as_slice(), 1.0);
            assert!(e < 1e-9, "seed {seed} tick {}: {e:e}", report.tick);
            assert!(!report.sweeps_exhausted);
            for (j, x) in exec.positions().iter().enumerate() {
                let range = s.joints()[j].limits.range();
                assert!(
                    range.is_none_or(|(lo, hi)| (lo..=hi).contains(x)),
                    "seed {seed}: joint {j} at {x}"
                );
            }
            ticks += 1;
            sweeps += report.sweeps;
            most = most.max(report.sweeps);
        }
    }
    println!(
        "{ticks} ticks warm-started: sweeps mean {:.2}, max {most}",
        f64::from(sweeps) / f64::from(ticks)
    );
}

/// A joint outside its range moves back at up to its speed limit, the
/// others do their best around it, and the tick is still the QP's optimum.
#[test]
fn a_start_outside_the_limits_moves_back_inside() {
    let (s, tasks, mu, mut q) = problem(8);
    q[0] = 3.5;
    let dt = 0.01;
    let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
    exec.set_positions(&q).unwrap();
    let want = qp::solve(&s, &q, &tasks, &mu, &bounds(&s, &q, dt)).unwrap();
    exec.tick(dt).unwrap();
    let got = exec.velocities();
    let e = common::rel(&got, want.qdot.as_slice(), 1.0);
    assert!(
        e < 1e-9,
        "{e:e}: {got:?} against {:?}",
        want.qdot.as_slice()
    );
    // 0.5 rad outside at 2 rad/s: back at full speed.
    assert_eq!(got[0], -2.0);
    for _ in 0..30 {
        exec.tick(dt).unwrap();
    }
    assert!(exec.positions()[0] <= 3.0, "{}", exec.positions()[0]);
}

/// With one sweep allowed, a tick whose bounds bind moves at a feasible
/// point and says the sweeps ran out; a velocity-only tick after it is the
/// unconstrained optimum again.
#[test]
fn sweeps_that_run_out_leave_a_feasible_point_and_say_so() {
    let mut ran_out = 0;
    for seed in 0..40 {
        let (s, tasks, mu, q) = problem(seed);
        let dt = 0.01;
        let c = bounds(&s, &q, dt);
        let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
        exec.set_max_sweeps(1).unwrap();
        exec.set_positions(&q).unwrap();
        let report = exec.tick(dt).unwrap().clone();
        assert!(report.sweeps <= 1);
        for (j, x) in exec.velocities().iter().enumerate() {
            assert!(
                c.lower[j] <= *x && *x <= c.upper[j],
                "seed {seed}: joint {j}"
            );
        }
        ran_out += usize::from(report.sweeps_exhausted);
        // A velocity-only tick: no bound, whatever was held.
        exec.set_positions(&q).unwrap();
        exec.tick(0.0).unwrap();
        let free = oracle::solve(&s, &q, &tasks, &mu).unwrap();
        let e = common::rel(&exec.velocities(), free.qdot.as_slice(), 1e-3);
        assert!(e < 1e-9, "seed {seed}: velocity-only tick off by {e:e}");
    }
    assert!(ran_out > 10, "only {ran_out} of 40 ran out of one sweep");
}

/// Tasks at two or three priority levels (ALGORITHM.md §10) under the
/// bounds: each tick's level costs equal the lexicographic QP's, a cascade
/// of QPs each holding the higher levels' optimal rows, level by level.
#[test]
fn a_bounded_hierarchy_is_the_lexicographic_qp_optimum() {
    let (mut binding, mut worst) = (0, 0.0f64);
    for seed in 0..100 {
        let (s, mut tasks, mu, q) = problem(2 * seed);
        let mut rng = Lcg(seed ^ 0xab);
        let levels = 2 + (seed % 2) as u32;
        for (k, t) in tasks.iter_mut().enumerate() {
            let level = if k == 0 {
                1
            } else {
                1 + (rng.next() * levels as f64) as u32 % levels
            };
            t.task = t.task.with_priority(level).unwrap();
        }
        if dpik::model::tasks::levels(&tasks) < 2 {
            continue;
        }
        let dt = 0.01;
        let c = bounds(&s, &q, dt);
        let want = qp::solve(&s, &q, &tasks, &mu, &c).unwrap();
        let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
        exec.set_positions(&q).unwrap();
        let report = exec.tick(dt).unwrap().clone();
        assert!(!report.sweeps_exhausted, "seed {seed}");
        let got = exec.velocities();
        let costs = oracle::costs_at(&s, &q, &tasks, &mu, &got).unwrap();
        for (k, (a, b)) in costs.iter().zip(&want.costs).enumerate() {
            assert!(
                a - b <= 1e-9 * (1.0 + b),
                "seed {seed}: level {} cost {a} against the QP's {b}",
                k + 1
            );
        }
        // The levels' costs decide; q̇ of a lowest level damped by 1e-4
        // moves by more than its cost does (the cascade holds the higher
        // levels' rows to Clarabel's 1e-12).
        let e = common::rel(&got, want.qdot.as_slice(), 1.0);
        assert!(e < 1e-6, "seed {seed}: {e:e} ({} sweeps)", report.sweeps);
        binding += usize::from(want.active.iter().any(Option::is_some));
        worst = worst.max(e);
    }
    assert!(
        binding > 20,
        "only {binding} hierarchies had a binding bound"
    );
    println!("hierarchies under bounds: {binding} binding, worst {worst:.1e}");
}

/// A joint's limits replaced (tighter, or none), and limits no joint can
/// have refused, naming the joint and the values.
#[test]
fn limits_set_by_name_are_checked() {
    let mut s = Structure::default_robot();
    let elbow = s.joint_index("left_elbow").unwrap();
    let tight = dpik::Limits {
        lower: -0.1,
        upper: 0.1,
        velocity: 0.5,
        acceleration: 20.0,
    };
    s.set_limits("left_elbow", tight).unwrap();
    assert_eq!(s.joints()[elbow].limits, tight);
    for (bad, says) in [
        (
            dpik::Limits {
                lower: f64::NAN,
                ..tight
            },
            "NaN",
        ),
        (
            dpik::Limits {
                velocity: 0.0,
                ..tight
            },
            "not above 0",
        ),
        (
            dpik::Limits {
                acceleration: -1.0,
                ..tight
            },
            "acceleration limit -1",
        ),
        (
            dpik::Limits {
                lower: 1.0,
                ..tight
            },
            "above upper",
        ),
    ] {
        let e = s.set_limits("left_elbow", bad).unwrap_err().to_string();
        assert!(e.contains("left_elbow") && e.contains(says), "{e}");
    }
    let e = s.set_limits("nope", tight).unwrap_err().to_string();
    assert!(e.contains("nope"), "{e}");
    assert_eq!(s.joints()[elbow].limits, tight);
}

/// Real robots asked for more than their speed limits allow: Panda's hand,
/// Talos's grippers while its soles hold; each tick the QP's optimum, and
/// the actor runtime (in-process) equal to the sequential executor bit for
/// bit, with the default sweeps and with one sweep a tick.
#[test]
fn real_robots_at_their_speed_limits_equal_the_qp_and_the_runtime_bit_for_bit() {
    use dpik::{Options, Runtime, TransportKind};
    let _serial = common::serial();
    let cases = [
        ("panda_description/urdf/panda.urdf", vec!["panda_hand_tcp"]),
        (
            "talos_data/robots/talos_reduced.urdf",
            vec![
                "gripper_left_base_link",
                "gripper_right_base_link",
                "left_sole_link",
                "right_sole_link",
            ],
        ),
    ];
    for (path, links) in cases {
        let s = common::robot(path);
        let mut tasks = common::pose_specs(&links);
        for (k, t) in tasks.iter_mut().enumerate() {
            let speed = if k < 2 { 2.0 } else { 0.0 };
            let theta: Vec<f64> = (0..6).map(|r| speed * (1.0 + r as f64)).collect();
            t.task.set_velocity(&theta).unwrap();
        }
        let mu = vec![1e-4; s.dof()];
        let damping = Damping::PerJoint(mu.clone());
        for sweeps in [dpik::Root::MAX_SWEEPS, 1] {
            let mut seq = Sequential::new(&s, &tasks, &damping).unwrap();
            seq.set_max_sweeps(sweeps).unwrap();
            let options = Options {
                transport: TransportKind::InProcess,
                ..Options::default()
            };
            let mut rt = Runtime::new(&s, &tasks, &damping, options).unwrap();
            rt.set_max_sweeps(sweeps).unwrap();
            let dt = 0.002;
            let (mut held, mut ran_out) = (0, 0);
            for _ in 0..20 {
                let q = seq.positions();
                let want = qp::solve(&s, &q, &tasks, &mu, &bounds(&s, &q, dt)).unwrap();
                let report = seq.tick(dt).unwrap().clone();
                rt.tick(dt).unwrap();
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&seq.velocities()),
                    bits(rt.velocities()),
                    "{path}, {sweeps} sweeps"
                );
                assert_eq!(bits(&seq.positions()), bits(rt.positions()), "{path}");
                if !report.sweeps_exhausted {
                    let e = common::rel(&seq.velocities(), want.qdot.as_slice(), 1.0);
                    assert!(e < 1e-9, "{path}: {e:e} ({} sweeps)", report.sweeps);
                }
                held = held.max(report.at_bound.len());
                ran_out += usize::from(report.sweeps_exhausted);
            }
            assert!(held >= 2, "{path}: {held} joints at a bound");
            // Cold, Talos's first tick (12 joints at their limits) takes
            // more than the default sweeps; warm-started, none does.
            if sweeps == 1 {
                assert!(ran_out > 0, "{path}: one sweep a tick never ran out");
            } else {
                assert!(
                    ran_out <= 1,
                    "{path}: {ran_out} ticks ran out of {sweeps} sweeps"
                );
            }
            rt.close().unwrap();
        }
    }
}

/// Acceleration limits (set by name: a URDF has none) bound each tick's
/// change of q̇ by `a · dt`: along 30 closed-loop ticks of random trees the
/// tick is the QP's optimum under its bounds from the last tick's q̇, and
/// q̇ moves by no more than the limit allows wherever the position and
/// speed limits leave room.
#[test]
fn acceleration_limits_bound_the_change_of_each_tick() {
    let (mut limited, mut ticks) = (0, 0);
    for seed in 0..20 {
        let (mut s, tasks, mu, q0) = problem(2 * seed);
        for name in s
            .joint_names()
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
        {
            let j = s.joint_index(&name).unwrap();
            let limits = dpik::Limits {
                acceleration: 30.0,
                ..s.joints()[j].limits
            };
            s.set_limits(&name, limits).unwrap();
        }
        let q0: Vec<f64> = q0.iter().map(|x| x.clamp(-2.5, 2.5)).collect();
        let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
        exec.set_positions(&q0).unwrap();
        let dt = 0.01;
        let mut last = vec![0.0; s.dof()];
        for _ in 0..30 {
            let q = exec.positions();
            let mut c = Constraints::free(s.dof());
            for (j, joint) in s.joints().iter().enumerate() {
                (c.lower[j], c.upper[j]) = joint.limits.bounds(q[j], last[j], dt);
            }
            let want = qp::solve(&s, &q, &tasks, &mu, &c).unwrap();
            let report = exec.tick(dt).unwrap().clone();
            let got = exec.velocities();
            if !report.sweeps_exhausted {
                let e = common::rel(&got, want.qdot.as_slice(), 1.0);
                assert!(e < 1e-9, "seed {seed} tick {}: {e:e}", report.tick);
            }
            for j in 0..s.dof() {
                assert!(
                    c.lower[j] <= got[j] && got[j] <= c.upper[j],
                    "seed {seed}: joint {j}"
                );
                let room = s.joints()[j].limits.velocity_bounds(q[j], dt);
                let step = (got[j] - last[j]).abs();
                if room.0 <= last[j] && last[j] <= room.1 {
                    assert!(
                        step <= 30.0 * dt * (1.0 + 1e-12),
                        "seed {seed}: joint {j} by {step}"
                    );
                }
                limited += usize::from(step >= 30.0 * dt * (1.0 - 1e-9));
            }
            last = got;
            ticks += 1;
        }
    }
    assert!(
        limited > 50,
        "the acceleration limit bound only {limited} joint-ticks"
    );
    println!("{ticks} ticks: {limited} joint-ticks at the acceleration limit");
}
