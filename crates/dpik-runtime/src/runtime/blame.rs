//! Which PCU caused a failed tick, from the reports that came.

use dpik_core::{FaultKind, FromPcu};
use dpik_model::structure::Network;

/// The cause of a failed tick, from the reports that came: a fault a PCU
/// raised itself (panic, non-finite or mistimed message) first; else a PCU
/// that a neighbour named as silent and that did not report — the deepest
/// such: a PCU above a dead one never hears from its children and never
/// begins the tick, so its parent names it too, in a report that may come
/// first; else the first PCU that did not report though all its children
/// did (timeouts cascade, so the first one to arrive is not the cause; a PCU
/// whose children all fell silent, such as a root whose only child died,
/// never began the tick and is not the cause either). On a relative task's
/// b-path (`fed[i]`: PCU `i` takes the coupling message from its parent)
/// the cascade also runs down: a PCU below a dead one never gets the
/// coupling pass and never begins, and its child names it; such a PCU
/// named while a PCU above it on the b-path, up to the common ancestor,
/// did not report either is not the cause. None if the tick is complete
/// and clean.
pub(super) fn blame(
    got: &[FromPcu],
    network: &Network,
    fed: &[bool],
) -> Option<(usize, FaultKind)> {
    let n = network.nodes.len();
    let reported = |i: usize| got.iter().any(|r| r.pcu as usize == i);
    let faults: Vec<(FaultKind, usize)> = got
        .iter()
        .filter_map(|r| r.report.status().fault_kind())
        .map(|(k, p)| (k, p.0 as usize))
        .collect();
    if let Some(&(k, p)) = faults.iter().find(|(k, _)| *k != FaultKind::Timeout) {
        return Some((p, k));
    }
    // Up the b-path to the common ancestor that opens the coupling pass:
    // one above that did not report kept it from coming (a PCU between
    // may have reported its own timeout in time, and one below it not).
    let waited_above = |p: usize| {
        let mut at = p;
        while fed.get(at).copied().unwrap_or(false) {
            match network.nodes[at].parent {
                Some(u) if !reported(u) => return true,
                Some(u) => at = u,
                None => return false,
            }
        }
        false
    };
    let named: Vec<(FaultKind, usize)> = faults
        .iter()
        .copied()
        .filter(|&(_, p)| p < n && !reported(p) && !waited_above(p))
        .collect();
    let above = |a: usize, b: usize| {
        let mut up = network.nodes[b].parent;
        while let Some(u) = up {
            if u == a {
                return true;
            }
            up = network.nodes[u].parent;
        }
        false
    };
    if let Some(&(k, p)) = named
        .iter()
        .find(|(_, p)| !named.iter().any(|(_, q)| above(*p, *q)))
    {
        return Some((p, k));
    }
    let silent = |i: usize| {
        let children = &network.nodes[i].children;
        !reported(i) && children.iter().all(|&c| reported(c))
    };
    if let Some(p) = (0..n).find(|&i| silent(i)) {
        return Some((p, FaultKind::Timeout));
    }
    faults.first().map(|&(k, p)| (p, k))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dpik_core::{PcuId, Report, Status, TickDone};
    use dpik_model::structure::{PcuKind, PcuNode};

    /// root 0 → joint 1 → Y node 2 → joints 3 and 4.
    fn tree() -> Network {
        let node = |i: usize, kind, parent, children: Vec<usize>| PcuNode {
            id: PcuId(i as u32),
            name: format!("pcu{i}"),
            kind,
            parent,
            children,
        };
        Network {
            nodes: vec![
                node(0, PcuKind::Root, None, vec![1]),
                node(1, PcuKind::Joint { joint: 0 }, Some(0), vec![2]),
                node(2, PcuKind::YNode { body: 2 }, Some(1), vec![3, 4]),
                node(3, PcuKind::Joint { joint: 1 }, Some(2), vec![]),
                node(4, PcuKind::Joint { joint: 2 }, Some(2), vec![]),
            ],
            owner: vec![0, 1, 2, 3, 4],
        }
    }

    fn tick(pcu: u32, status: Status) -> FromPcu {
        FromPcu {
            pcu,
            report: Report::Tick(TickDone::new(1, status)),
        }
    }

    fn ok(pcus: &[u32]) -> Vec<FromPcu> {
        pcus.iter().map(|&p| tick(p, Status::OK)).collect()
    }

    fn timeout(by: u32, names: u32) -> FromPcu {
        tick(by, Status::fault(FaultKind::Timeout, PcuId(names)))
    }

    #[test]
    fn a_complete_clean_tick_blames_nobody() {
        assert_eq!(blame(&ok(&[0, 1, 2, 3, 4]), &tree(), &[]), None);
    }

    #[test]
    fn a_raised_fault_beats_the_timeouts_it_caused() {
        let mut got = ok(&[3]);
        got.push(timeout(2, 4));
        got.push(tick(4, Status::fault(FaultKind::NonFinite, PcuId(4))));
        got.push(timeout(1, 2));
        assert_eq!(blame(&got, &tree(), &[]), Some((4, FaultKind::NonFinite)));
    }

    #[test]
    fn a_neighbour_names_the_silent_pcu() {
        // Tip 4 died: the Y node times out naming it; nothing else came.
        let mut got = ok(&[3]);
        got.push(timeout(2, 4));
        assert_eq!(blame(&got, &tree(), &[]), Some((4, FaultKind::Timeout)));
    }

    #[test]
    fn the_deepest_named_pcu_is_blamed_whichever_report_comes_first() {
        // Joint 3 died. The Y node, which heard from tip 4, names it; joint
        // 1 never heard from the Y node, never began the tick, and the root
        // names it, in a report that may come first.
        let mut got = vec![timeout(0, 1)];
        got.extend(ok(&[4]));
        got.push(timeout(2, 3));
        assert_eq!(blame(&got, &tree(), &[]), Some((3, FaultKind::Timeout)));
        got.reverse();
        assert_eq!(blame(&got, &tree(), &[]), Some((3, FaultKind::Timeout)));
    }

    #[test]
    fn below_a_dead_pcu_on_a_b_path_the_one_that_never_began_is_not_blamed() {
        // A relative task's b-path 3 → Y node 2 → joint 1, its coupling pass
        // from the root down. Joint 1 died: the root names it; the Y node
        // never got the coupling and never began, and tip 3 names it.
        let mut got = vec![timeout(3, 2), timeout(0, 1)];
        got.extend(ok(&[4]));
        let fed = [false, true, true, true, false];
        assert_eq!(blame(&got, &tree(), &fed), Some((1, FaultKind::Timeout)));
        got.reverse();
        assert_eq!(blame(&got, &tree(), &fed), Some((1, FaultKind::Timeout)));
        // Without the paths, the deepest named: the Y node.
        assert_eq!(blame(&got, &tree(), &[]), Some((2, FaultKind::Timeout)));
    }

    #[test]
    fn without_names_the_first_silent_pcu_whose_children_spoke_is_blamed() {
        // Joint 1 fell silent after its child reported; the root never began.
        let got = ok(&[2, 3, 4]);
        assert_eq!(blame(&got, &tree(), &[]), Some((1, FaultKind::Timeout)));
    }

    #[test]
    fn a_timeout_naming_a_pcu_that_reported_falls_back_to_the_silent_one() {
        // The Y node blamed tip 3, which did report (late): the silent one is 1.
        let mut got = ok(&[3, 4]);
        got.push(timeout(2, 3));
        assert_eq!(blame(&got, &tree(), &[]), Some((1, FaultKind::Timeout)));
    }
}
