//! Each PCU's part in the coupled paths of relative tasks (ALGORITHM.md §9),
//! told to its wiring: which of its edges carry the coupled messages. The
//! paths themselves are the model's ([`dpik_model::coupling::find`]).

use dpik_model::coupling::Coupling;
use dpik_transport::{PathRole, Wiring};

/// Tells each PCU's wiring its part in the coupled paths of `couplings`:
/// which of its edges carry the coupled messages.
pub(crate) fn wire(wirings: &mut [Wiring], couplings: &[Coupling]) {
    let port = |w: &Wiring, child: usize| w.children.iter().position(|&c| c == child);
    for c in couplings {
        for (b, path) in [(false, &c.a), (true, &c.b)] {
            for (k, &i) in path.iter().enumerate() {
                let child = k.checked_sub(1).and_then(|j| port(&wirings[i], path[j]));
                wirings[i].path = PathRole::Path { b, child };
            }
        }
        let meet = &wirings[c.meet];
        let a = c.a.last().and_then(|&i| port(meet, i));
        let b = c.b.last().and_then(|&i| port(meet, i));
        wirings[c.meet].path = PathRole::Meet { a, b };
    }
}
