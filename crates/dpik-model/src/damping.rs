//! Per-joint damping μ (ALGORITHM.md §2).

use crate::error::{Error, Result};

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

impl Damping {
    /// This damping of a robot whose joints are `from`, for a robot whose
    /// joints are `to` (modules joined or left): uniform stays uniform; per
    /// joint, each joint of `to` takes the μ it had by name in `from`, a
    /// joint new to it [`Damping::DEFAULT_MU`].
    pub fn carried(&self, from: &[&str], to: &[&str]) -> Damping {
        match self {
            Damping::Uniform(mu) => Damping::Uniform(*mu),
            Damping::PerJoint(mu) => Damping::PerJoint(
                to.iter()
                    .map(|j| {
                        from.iter()
                            .position(|f| f == j)
                            .and_then(|k| mu.get(k).copied())
                            .unwrap_or(Damping::DEFAULT_MU)
                    })
                    .collect(),
            ),
        }
    }
}
