//! Strict priorities (ALGORITHM.md §10): the distributed tick against the
//! centralized lexicographic least squares of the oracle, level by level,
//! on random chains and trees, rank-deficient levels, shared bodies,
//! relative tasks, both forms, Talos, and a level-1 singularity.

mod common;
use common::*;
use dpik::prelude::*;
use dpik::{oracle, Form};

/// `tasks` spread over `levels` priority levels: the first `levels` tasks
/// one to each level (so that every level has one), the rest at random.
fn leveled(tasks: Vec<TaskSpec>, levels: usize, rng: &mut Lcg) -> Vec<TaskSpec> {
    tasks
        .into_iter()
        .enumerate()
        .map(|(i, mut t)| {
            let level = if i < levels {
                i + 1
            } else {
                1 + (rng.next() * levels as f64) as usize % levels
            };
            t.task = t.task.with_priority(level as u32).unwrap();
            t
        })
        .collect()
}

/// One tick of the DP against the oracle.
struct Miss {
    /// Per level, `|γ_k − cost_k(q̇_DP)|`: the root's report against what
    /// the joints did.
    reported: Vec<f64>,
    /// Per level, `|cost_k(q̇_DP) − c_k|` against the oracle's optimum.
    optimum: Vec<f64>,
    /// The relative q̇ error where the optimum is unique (every μ > 0),
    /// else 0.
    qdot: f64,
    /// Where the tick found a level near-singular.
    near_singular: Vec<(usize, u32)>,
}

/// One tick of the DP in `form`, each cost relative to its level's scale
/// (the larger of its cost at rest, `‖W^½ θ̄_k‖²`, and at the optimum,
/// where the lowest level's damping can outweigh it).
fn miss(s: &Structure, q: &[f64], tasks: &[TaskSpec], mu: &[f64], form: Form) -> Miss {
    let damping = Damping::PerJoint(mu.to_vec());
    let mut exec = Sequential::with_form(s, tasks, &damping, form).unwrap();
    exec.set_positions(q).unwrap();
    let report = exec.tick(0.0).unwrap();
    let (gammas, near_singular) = (report.gammas.clone(), report.near_singular.clone());
    let qdot = exec.velocities();
    let best = oracle::solve(s, q, tasks, mu).unwrap();
    let reached = oracle::costs_at(s, q, tasks, mu, &qdot).unwrap();
    let rest = oracle::costs_at(s, q, tasks, mu, &vec![0.0; s.dof()]).unwrap();
    assert_eq!(gammas.len(), best.costs.len());
    let scale = |k: usize| rest[k].max(best.costs[k]).max(1e-12);
    let levels = 0..gammas.len();
    let unique = mu.iter().all(|&m| m > 0.0);
    Miss {
        reported: levels
            .clone()
            .map(|k| (gammas[k] - reached[k]).abs() / scale(k))
            .collect(),
        optimum: levels
            .map(|k| (reached[k] - best.costs[k]).abs() / scale(k))
            .collect(),
        qdot: if unique {
            rel(&qdot, best.qdot.as_slice(), 1e-3)
        } else {
            0.0
        },
        near_singular,
    }
}

fn worst(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, &v| m.max(v))
}

/// [`miss`] in the square-root form (that of every hierarchy): the root's
/// reports true, every level and q̇ equal to the oracle's, to 1e-9. Adds
/// to `count` the ticks checked and those that reported a level
/// near-singular (exact all the same).
fn equal_the_oracle(
    s: &Structure,
    q: &[f64],
    tasks: &[TaskSpec],
    mu: &[f64],
    what: &str,
    count: &mut Count,
) {
    {
        let form = Form::SquareRoot;
        let m = miss(s, q, tasks, mu, form);
        count.ticks += 1;
        let shown = |x: &[f64]| x.iter().map(|v| format!("{v:.1e}")).collect::<Vec<_>>();
        assert!(
            worst(&m.reported) < 1e-9,
            "{what}, {form:?}: γ {:?}",
            shown(&m.reported)
        );
        count.near_singular += usize::from(!m.near_singular.is_empty());
        assert!(
            worst(&m.optimum) < 1e-9 && m.qdot < 1e-9,
            "{what}, {form:?}: levels {:?}, q̇ {:.1e}",
            shown(&m.optimum),
            m.qdot
        );
    }
}

/// Ticks checked against the oracle, and of them those that reported a
/// level near-singular.
#[derive(Default, Debug)]
struct Count {
    ticks: usize,
    near_singular: usize,
}

impl Count {
    /// Some ticks checked, and at least one near-singular where `near`.
    fn done(&self, near: bool) {
        eprintln!("{self:?}");
        assert!(
            self.ticks > 0 && (!near || self.near_singular > 0),
            "{self:?}"
        );
    }
}

fn random_q(s: &Structure, rng: &mut Lcg) -> Vec<f64> {
    (0..s.dof()).map(|_| 2.5 * rng.sym()).collect()
}

fn pick(links: &[String], rng: &mut Lcg) -> String {
    links[(rng.next() * links.len() as f64) as usize % links.len()].clone()
}

/// `count` random absolute tasks on random links, over `levels` levels.
fn drawn(links: &[String], count: usize, levels: usize, rng: &mut Lcg) -> Vec<TaskSpec> {
    let tasks = (0..count)
        .map(|_| random_task(&pick(links, rng), None, rng))
        .collect();
    leveled(tasks, levels, rng)
}

#[test]
fn two_to_four_levels_on_random_chains_and_trees_equal_the_oracle() {
    let mut count = Count::default();
    for seed in 0..200u64 {
        let mut rng = Lcg(seed ^ 0x1e7e15);
        let (s, links) = if seed % 2 == 0 {
            let s = Structure::from_urdf_str(&chain_urdf(3 + seed as usize % 20, seed)).unwrap();
            let links = s.link_names().iter().map(|l| l.to_string()).collect();
            (s, links)
        } else {
            let (xml, links) = tree_urdf(3 + seed as usize % 40, seed);
            (Structure::from_urdf_str(&xml).unwrap(), links)
        };
        let levels = 2 + seed as usize % 3;
        let many = levels + (rng.next() * 3.0) as usize;
        let tasks = drawn(&links, many, levels, &mut rng);
        let q = random_q(&s, &mut rng);
        // Damped (both forms), and undamped on every other joint (the
        // square-root form).
        let mu: Vec<f64> = (0..s.dof())
            .map(|_| 10f64.powf(-4.0 * rng.next()))
            .collect();
        equal_the_oracle(&s, &q, &tasks, &mu, &format!("seed {seed}"), &mut count);
        let mu: Vec<f64> = mu
            .iter()
            .enumerate()
            .map(|(i, &m)| if i % 2 == 0 { 0.0 } else { m })
            .collect();
        equal_the_oracle(
            &s,
            &q,
            &tasks,
            &mu,
            &format!("seed {seed}, undamped"),
            &mut count,
        );
    }
    count.done(false);
}

/// A task of `kind` on `link` at `level`, toward the velocity `theta`.
fn at(link: &str, kind: TaskKind, level: u32, theta: &[f64]) -> TaskSpec {
    let mut task = Task::of(kind).with_priority(level).unwrap();
    task.set_velocity(theta).unwrap();
    TaskSpec::new(link, task)
}

/// The benchmark's centralized cascade is the oracle's solve, made fast.
#[test]
fn the_centralized_cascade_equals_the_oracle() {
    for seed in 0..40u64 {
        let mut rng = Lcg(seed ^ 0xca5cade);
        let (xml, links) = tree_urdf(3 + seed as usize % 30, seed);
        let s = Structure::from_urdf_str(&xml).unwrap();
        let levels = 1 + seed as usize % 4;
        let tasks = drawn(&links, levels + 2, levels, &mut rng);
        let q = random_q(&s, &mut rng);
        let mu: Vec<f64> = (0..s.dof())
            .map(|_| 10f64.powf(-4.0 * rng.next()))
            .collect();
        let mut cascade = oracle::Cascade::new(&s, &tasks, &mu).unwrap();
        let want = oracle::solve(&s, &q, &tasks, &mu).unwrap();
        let got = cascade.step(&q).to_vec();
        assert!(rel(&got, want.qdot.as_slice(), 1e-3) < 1e-9, "seed {seed}");
    }
}

#[test]
fn rank_deficient_levels_and_tasks_on_shared_bodies_equal_the_oracle() {
    let mut count = Count::default();
    let s = Structure::from_urdf_str(&chain_urdf(14, 7)).unwrap();
    let mut rng = Lcg(31);
    let v = |rng: &mut Lcg, m: usize| -> Vec<f64> { (0..m).map(|_| rng.sym()).collect() };
    for case in 0..12 {
        let q = random_q(&s, &mut rng);
        let tasks = vec![
            // Level 1: the tip's position, and the same rows again (a
            // rank-deficient level).
            at("l14", TaskKind::Position, 1, &v(&mut rng, 3)),
            at("l14", TaskKind::Position, 1, &v(&mut rng, 3)),
            // Level 2: the tip's pose (its position rows already decided
            // by level 1: only the orientation is free), a mid body.
            at("l14", TaskKind::Pose, 2, &v(&mut rng, 6)),
            at("l7", TaskKind::Position, 2, &v(&mut rng, 3)),
            // Level 3: a body level 1 and 2 leave no freedom to (l3's
            // joints are all taken? not always: the oracle decides), and
            // the tip once more.
            at("l3", TaskKind::Pose, 3, &v(&mut rng, 6)),
            at("l14", TaskKind::Orientation, 3, &v(&mut rng, 3)),
        ];
        let mu = if case % 2 == 0 {
            vec![1e-3; s.dof()]
        } else {
            vec![0.0; s.dof()]
        };
        equal_the_oracle(&s, &q, &tasks, &mu, &format!("case {case}"), &mut count);
    }
    count.done(false);
}

#[test]
fn relative_tasks_at_any_level_equal_the_oracle() {
    let mut count = Count::default();
    let mut drawn = [0usize; 3];
    for seed in 0..60u64 {
        let (xml, links) = tree_urdf(4 + seed as usize % 30, seed);
        let s = Structure::from_urdf_str(&xml).unwrap();
        let mut rng = Lcg(seed ^ 0xbeef);
        let levels = 2 + seed as usize % 2;
        let mut tasks: Vec<TaskSpec> = Vec::new();
        // One relative task at a random level (pairs the executor refuses,
        // for sharing a PCU with another path, drawn again), absolute ones
        // at every level.
        for _ in 0..20 {
            let (a, b) = (pick(&links, &mut rng), pick(&links, &mut rng));
            let level = 1 + (rng.next() * levels as f64) as u32 % levels as u32;
            let mut t = random_task(&a, Some(&b), &mut rng);
            t.task = t.task.with_priority(level).unwrap();
            if Sequential::new(&s, &[t.clone()], &Damping::Uniform(1e-3)).is_ok() {
                drawn[level as usize - 1] += 1;
                tasks.push(t);
                break;
            }
        }
        for level in 1..=levels {
            let mut t = random_task(&pick(&links, &mut rng), None, &mut rng);
            t.task = t.task.with_priority(level as u32).unwrap();
            tasks.push(t);
        }
        let q = random_q(&s, &mut rng);
        let mu: Vec<f64> = (0..s.dof())
            .map(|_| 10f64.powf(-3.0 * rng.next()))
            .collect();
        equal_the_oracle(&s, &q, &tasks, &mu, &format!("seed {seed}"), &mut count);
        let mu = vec![0.0; s.dof()];
        equal_the_oracle(
            &s,
            &q,
            &tasks,
            &mu,
            &format!("seed {seed}, undamped"),
            &mut count,
        );
    }
    assert!(
        drawn.iter().all(|&n| n >= 5),
        "relative tasks per level: {drawn:?}"
    );
    count.done(false);
}

#[test]
fn talos_feet_then_hands_then_head_equal_the_oracle() {
    let mut count = Count::default();
    let s = robot("talos_data/robots/talos_reduced.urdf");
    let mut rng = Lcg(41);
    let v = |rng: &mut Lcg, m: usize| -> Vec<f64> { (0..m).map(|_| rng.sym()).collect() };
    for case in 0..6 {
        let tasks = vec![
            at("left_sole_link", TaskKind::Pose, 1, &v(&mut rng, 6)),
            at("right_sole_link", TaskKind::Pose, 1, &v(&mut rng, 6)),
            at("gripper_left_base_link", TaskKind::Pose, 2, &v(&mut rng, 6)),
            at(
                "gripper_right_base_link",
                TaskKind::Pose,
                2,
                &v(&mut rng, 6),
            ),
            at("head_2_link", TaskKind::Orientation, 3, &v(&mut rng, 3)),
        ];
        let q: Vec<f64> = s.neutral().iter().map(|x| x + 0.3 * rng.sym()).collect();
        let mu = vec![if case < 3 { 1e-4 } else { 0.0 }; s.dof()];
        equal_the_oracle(&s, &q, &tasks, &mu, &format!("case {case}"), &mut count);
        // Each leg's six joints meet its foot's pose: level 1's cost is
        // nil (to rounding of its size at rest).
        let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
        exec.set_positions(&q).unwrap();
        let report = exec.tick(0.0).unwrap();
        let rest = oracle::costs_at(&s, &q, &tasks, &mu, &vec![0.0; s.dof()]).unwrap();
        assert_eq!(report.gammas.len(), 3);
        let feet = report.gammas[0] / rest[0];
        assert!(feet < 1e-12, "case {case}: feet {feet:e}");
    }
    count.done(true);
}

/// A planar arm of three revolute joints about z, links along x.
fn planar_arm() -> Structure {
    let mut xml = String::from("<robot name=\"planar\"><link name=\"base\"/>");
    let mut parent = "base".to_string();
    for (i, x) in [0.0, 0.5, 0.4].iter().enumerate() {
        let child = format!("link{}", i + 1);
        xml += &format!(
            "<link name=\"{child}\"/><joint name=\"j{}\" type=\"revolute\"><parent link=\"{parent}\"/>\
             <child link=\"{child}\"/><origin xyz=\"{x} 0 0\"/><axis xyz=\"0 0 1\"/>\
             <limit lower=\"-3\" upper=\"3\" velocity=\"2\" effort=\"1\"/></joint>",
            i + 1
        );
        parent = child;
    }
    xml += "<link name=\"tip\"/><joint name=\"tool\" type=\"fixed\"><parent link=\"link3\"/>\
            <child link=\"tip\"/><origin xyz=\"0.3 0 0\"/></joint></robot>";
    Structure::from_urdf_str(&xml).unwrap()
}

/// The planar arm's stretched singularity (`q₂ = q₃ = t`, `t` from −0.02
/// to 0.02 rad in 401 steps), with level 1 the tip's x and y asked along
/// the arm (its direction in the world) and level 2 its heading: each step
/// `(i, q, tasks)`.
fn through_the_singularity() -> impl Iterator<Item = (i32, [f64; 3], Vec<TaskSpec>)> {
    let rows = [
        [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
    ];
    let reach = Task::new(Selection::new(&rows).unwrap(), Pose::identity())
        .unwrap()
        .with_priority(1)
        .unwrap();
    let heading = Selection::new(&[[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]).unwrap();
    let turn = Task::new(heading, Pose::identity())
        .unwrap()
        .with_priority(2)
        .unwrap();
    (-200..=200).map(move |i| {
        let t = 1e-4 * f64::from(i);
        let q = [0.3, t, t];
        let (mut reach, mut turn) = (reach, turn);
        reach
            .set_velocity(&[0.1 * q[0].cos(), 0.1 * q[0].sin()])
            .unwrap();
        turn.set_velocity(&[0.2]).unwrap();
        (
            i,
            q,
            vec![TaskSpec::new("tip", reach), TaskSpec::new("tip", turn)],
        )
    })
}

/// Level 1, the tip's x and y, through the arm's stretched singularity
/// (`q₂ = q₃ = 0`, where no joint moves the tip along the arm) with a
/// velocity target along it; level 2, the tip's heading. The tick equals
/// the oracle all through, reports the level near-singular around the
/// singularity, and its q̇ stays within the rank rule's bound: it peaks
/// where the radial direction is weakest but still counted, and drops at
/// the singularity itself, where the rule hands the joints to level 2.
#[test]
fn a_level_one_singularity_is_passed_through_exactly_and_reported() {
    let s = planar_arm();
    let mu = vec![1e-6; 3];
    let (mut peak, mut at_singularity, mut near) = (0.0f64, f64::NAN, 0);
    for (i, q, tasks) in through_the_singularity() {
        let mut count = Count::default();
        equal_the_oracle(&s, &q, &tasks, &mu, &format!("t = {:e}", q[1]), &mut count);
        near += count.near_singular;
        let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
        exec.set_positions(&q).unwrap();
        exec.tick(0.0).unwrap();
        let v = exec.velocities();
        let top = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        peak = peak.max(top);
        if i == 0 {
            at_singularity = top;
        }
    }
    eprintln!("peak |q̇| {peak:.3e} rad/s, at the singularity {at_singularity:.3e}, near-singular ticks {near}");
    // 0.1 m/s along the arm at unit weight: the rule's gains bound q̇ by
    // 0.1 / √(RANK_TOLERANCE · scale · ‖s‖²) with scale, ‖s‖² ≥ 1.
    assert!(peak < 0.1 / dpik::RANK_TOLERANCE.sqrt(), "peak {peak:e}");
    assert!(
        at_singularity < 10.0,
        "at the singularity {at_singularity:e}"
    );
    assert!(near > 0);
}

/// The same pass through the singularity in moving ticks (dt = 10 ms):
/// the joints' speed limits (2 rad/s) are exact bounds of the hierarchy
/// (ALGORITHM.md §12), so q̇ stays within them where the exact unbounded
/// tick peaks at thousands of rad/s, and each tick's level costs equal the
/// lexicographic QP's under the same bounds (a cascade of QPs, Clarabel):
/// level 1 does its best within the bounds, level 2 within level 1's.
#[test]
fn a_level_one_singularity_in_moving_ticks_keeps_q_dot_within_its_bounds() {
    use dpik::model::qp::{self, Constraints};
    let s = planar_arm();
    let mu = vec![1e-6; 3];
    let dt = 0.01;
    let (mut peak, mut held) = (0.0f64, 0);
    for (_, q, tasks) in through_the_singularity() {
        let t = q[1];
        let mut exec = Sequential::new(&s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
        exec.set_positions(&q).unwrap();
        let report = exec.tick(dt).unwrap().clone();
        assert!(!report.sweeps_exhausted, "t = {t:e}");
        let v = exec.velocities();
        peak = peak.max(v.iter().fold(0.0f64, |m, x| m.max(x.abs())));
        held += usize::from(!report.at_bound.is_empty());
        let mut bounds = Constraints::free(3);
        for (j, joint) in s.joints().iter().enumerate() {
            (bounds.lower[j], bounds.upper[j]) = joint.limits.velocity_bounds(q[j], dt);
        }
        let want = qp::solve(&s, &q, &tasks, &mu, &bounds).unwrap();
        let got = oracle::costs_at(&s, &q, &tasks, &mu, &v).unwrap();
        for (k, (a, b)) in got.iter().zip(&want.costs).enumerate() {
            assert!(
                a - b <= 1e-9 * (1.0 + b),
                "t = {t:e}: level {} cost {a} against {b}",
                k + 1
            );
        }
    }
    eprintln!("moving ticks: peak |q̇| {peak:.3} rad/s, {held} of 401 with a joint at its limit");
    assert!(peak <= 2.0, "peak {peak}");
    assert!(held > 0);
}

#[test]
fn a_hierarchy_in_the_information_form_is_refused() {
    let s = planar_arm();
    let tasks = vec![
        at("tip", TaskKind::Position, 1, &[0.1, 0.0, 0.0]),
        at("tip", TaskKind::Orientation, 2, &[0.0, 0.0, 0.1]),
    ];
    let err = Sequential::with_form(&s, &tasks, &Damping::Uniform(1e-3), Form::Information)
        .err()
        .expect("refused");
    assert!(
        matches!(err, dpik::Error::InformationForm { levels: 2 }),
        "{err}"
    );
    assert!(err.to_string().contains("square-root form"), "{err}");
    // Without a form: the square-root form.
    let exec = Sequential::new(&s, &tasks, &Damping::Uniform(1e-3)).unwrap();
    assert_eq!(exec.form(), Form::SquareRoot);
}
