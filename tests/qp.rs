//! The constrained tick's centralized reference (ALGORITHM.md §12): §2's
//! cost under joint velocity bounds and inequality rows, by Clarabel, its
//! active set solved exactly and its KKT conditions checked — on random
//! chains and trees, with bounds that bind, bounds that exclude standing
//! still (a start outside the limits), rows, and what is refused.

mod common;

use common::{random_task, tree_urdf, Lcg};
use dpik::model::oracle;
use dpik::model::qp::{self, Constraints, Row, Side};
use dpik::Structure;
use nalgebra::DVector;

/// A random tree, its tasks, damping (some joints undamped) and q.
fn problem(seed: u64) -> (Structure, Vec<dpik::TaskSpec>, Vec<f64>, Vec<f64>) {
    let mut rng = Lcg(seed);
    let n = 3 + (rng.next() * 20.0) as usize;
    let (xml, links) = tree_urdf(n, seed);
    let s = Structure::from_urdf_str(&xml).unwrap();
    let tasks = (0..1 + (rng.next() * 3.0) as usize)
        .map(|_| {
            let l =
                &links[1 + (rng.next() * (links.len() - 1) as f64) as usize % (links.len() - 1)];
            random_task(l, None, &mut rng)
        })
        .collect();
    let mu = (0..s.dof())
        .map(|_| {
            if rng.next() < 0.3 {
                0.0
            } else {
                1e-3 * rng.next()
            }
        })
        .collect();
    let q = (0..s.dof()).map(|_| rng.sym()).collect();
    (s, tasks, mu, q)
}

#[test]
fn without_constraints_the_qp_is_the_oracle() {
    for seed in 0..40 {
        let (s, tasks, mu, q) = problem(seed);
        let free = qp::solve(&s, &q, &tasks, &mu, &Constraints::free(s.dof())).unwrap();
        let exact = oracle::solve(&s, &q, &tasks, &mu).unwrap();
        let e = common::rel(free.qdot.as_slice(), exact.qdot.as_slice(), 1e-3);
        assert!(e < 1e-9, "seed {seed}: {e:e}");
        assert!(
            (free.cost - exact.cost).abs() <= 1e-9 * (1.0 + exact.cost),
            "seed {seed}"
        );
        assert!(free.active.iter().all(Option::is_none));
    }
}

/// Bounds drawn around the unconstrained optimum so that about a third
/// bind, a few excluding 0 (a joint outside its limits must move back),
/// and rows that the unconstrained optimum violates: the solution is
/// feasible, its KKT conditions hold to 1e-9, its cost is no lower than
/// the unconstrained one, and it binds what it reports.
#[test]
fn bounds_and_rows_that_bind_are_met_at_a_kkt_point() {
    let (mut binding, mut outside, mut rows_on, mut worst) = (0, 0, 0, 0.0f64);
    for seed in 0..200 {
        let (s, tasks, mu, q) = problem(seed);
        let n = s.dof();
        let free = oracle::solve(&s, &q, &tasks, &mu).unwrap();
        let x = &free.qdot;
        let mut rng = Lcg(seed ^ 0x5eed);
        let mut c = Constraints::free(n);
        for i in 0..n {
            let r = rng.next();
            let w = 0.2 + x[i].abs();
            if r < 0.3 {
                // Cuts the free optimum off.
                c.upper[i] = x[i] - 0.5 * w * rng.next();
                c.lower[i] = c.upper[i] - w;
            } else if r < 0.4 {
                // Excludes standing still: a joint outside its limits.
                c.lower[i] = 0.05 + rng.next();
                c.upper[i] = c.lower[i] + rng.next();
                outside += 1;
            } else if r < 0.8 {
                c.lower[i] = x[i] - w;
                c.upper[i] = x[i] + w;
            }
        }
        if seed % 2 == 0 {
            for _ in 0..1 + (rng.next() * 3.0) as usize {
                let a = DVector::from_fn(n, |_, _| rng.sym());
                // Violated by the free optimum by up to 0.3.
                let b = a.dot(x) + 0.3 * rng.next();
                c.rows.push(Row { a, b });
            }
        }
        let sol = match qp::solve(&s, &q, &tasks, &mu, &c) {
            Ok(sol) => sol,
            // Random rows and boxes may leave nothing feasible.
            Err(dpik::ModelError::Qp { message }) if message.contains("no velocity") => continue,
            Err(e) => panic!("seed {seed}: {e}"),
        };
        worst = worst.max(sol.kkt);
        assert!(sol.kkt < 1e-9, "seed {seed}: KKT residual {:e}", sol.kkt);
        // Active: at the bound to 1e-9 of the solution's scale.
        let tol = 1e-9 * (1.0 + sol.qdot.amax());
        for i in 0..n {
            let v = sol.qdot[i];
            assert!(
                c.lower[i] - 1e-12 <= v && v <= c.upper[i] + 1e-12,
                "seed {seed} joint {i}"
            );
            match sol.active[i] {
                Some(Side::Lower) => {
                    assert!((v - c.lower[i]).abs() <= tol, "seed {seed} joint {i}")
                }
                Some(Side::Upper) => {
                    assert!((v - c.upper[i]).abs() <= tol, "seed {seed} joint {i}")
                }
                None => {}
            }
        }
        binding += sol.active.iter().filter(|a| a.is_some()).count();
        rows_on += sol.row_multipliers.iter().filter(|&&l| l > 0.0).count();
        assert!(
            sol.cost >= free.cost - 1e-9 * (1.0 + free.cost),
            "seed {seed}"
        );
    }
    eprintln!("{binding} bounds and {rows_on} rows bind, {outside} boxes exclude 0; worst KKT residual {worst:.1e}");
    assert!(binding > 200 && rows_on > 20 && outside > 50);
}

#[test]
fn constraints_that_cannot_be_used_are_refused_by_name() {
    let (s, tasks, mu, q) = problem(3);
    let n = s.dof();
    let name = s.joint_names()[0].to_string();
    let err = |c: &Constraints| qp::solve(&s, &q, &tasks, &mu, c).unwrap_err().to_string();
    let mut c = Constraints::free(n);
    c.lower[0] = 1.0;
    c.upper[0] = 0.0;
    let e = err(&c);
    assert!(e.contains(&name) && e.contains("[1, 0]"), "{e}");
    c.upper[0] = f64::NAN;
    assert!(err(&c).contains(&name));
    let mut bad_mu = mu.clone();
    bad_mu[0] = -1.0;
    let e = qp::solve(&s, &q, &tasks, &bad_mu, &Constraints::free(n))
        .unwrap_err()
        .to_string();
    assert!(e.contains(&name) && e.contains("damping -1"), "{e}");
    let mut c = Constraints::free(n);
    c.lower.pop();
    assert!(err(&c).contains("lower bounds"), "{}", err(&c));
    let mut c = Constraints::free(n);
    c.rows.push(Row {
        a: DVector::zeros(n + 1),
        b: 0.0,
    });
    assert!(err(&c).contains("row 0"), "{}", err(&c));
    // q̇_0 ≤ 0 and q̇_0 ≥ 1: nothing is feasible.
    let mut c = Constraints::free(n);
    c.upper[0] = 0.0;
    let mut a = DVector::zeros(n);
    a[0] = 1.0;
    c.rows.push(Row { a, b: 1.0 });
    assert!(err(&c).contains("no velocity satisfies"), "{}", err(&c));
}
