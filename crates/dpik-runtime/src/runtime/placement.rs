//! Where the PCUs run (ALGORITHM.md §8): a [`Placement`] says how many worker
//! threads the network is cut into, and [`Parts::of`] cuts it into connected
//! parts, one per worker. Inside a part, messages are handed over in memory;
//! between parts they take the transport.

use dpik_model::structure::Network;
use dpik_transport::{PathRole, Wiring};
use std::num::NonZeroUsize;

/// How the PCUs of a network are placed on execution contexts.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Placement {
    /// One thread per PCU: the model of one processor per module.
    Pcu,
    /// One worker thread per core (the default), each running a connected
    /// part of the structure.
    #[default]
    ThreadsAuto,
    /// `N` worker threads.
    Threads(NonZeroUsize),
    /// The parts of `threads:N`, each in a worker process of its own.
    Processes(NonZeroUsize),
    /// The parts a placement file names (`FILE.toml`), each on a thread, a
    /// worker process or a worker on another host, over iceoryx2 on this
    /// host and Zenoh to the others (see [`HostPlan`](super::HostPlan)).
    Hosts(std::path::PathBuf),
    /// Each PCU on the module process that carries it (`dpik modules run`),
    /// the modules found by discovery from the base module of this name
    /// (`modules:BASE`).
    Modules(String),
}

impl Placement {
    /// The grammar, for messages.
    pub const GRAMMAR: &'static str =
        "pcu, threads:N, threads:auto, processes:N, FILE.toml or modules:BASE";

    /// How many workers this placement asks for on `pcus` PCUs (never more
    /// than there are PCUs).
    pub fn workers(&self, pcus: usize) -> usize {
        let asked = match self {
            Placement::Pcu => pcus,
            Placement::ThreadsAuto => std::thread::available_parallelism().map_or(1, |n| n.get()),
            Placement::Threads(n) | Placement::Processes(n) => n.get(),
            // The file or the modules say; see HostPlan::parts.
            Placement::Hosts(_) | Placement::Modules(_) => 1,
        };
        asked.clamp(1, pcus.max(1))
    }
}

impl std::fmt::Display for Placement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Placement::Pcu => write!(f, "pcu"),
            Placement::ThreadsAuto => write!(f, "threads:auto"),
            Placement::Threads(n) => write!(f, "threads:{n}"),
            Placement::Processes(n) => write!(f, "processes:{n}"),
            Placement::Hosts(file) => write!(f, "{}", file.display()),
            Placement::Modules(base) => write!(f, "modules:{base}"),
        }
    }
}

impl std::str::FromStr for Placement {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Placement, String> {
        let bad = || format!("unknown placement '{s}': use {}", Placement::GRAMMAR);
        if s.ends_with(".toml") {
            return Ok(Placement::Hosts(s.into()));
        }
        if let Some(base) = s.strip_prefix("modules:").filter(|b| !b.is_empty()) {
            return Ok(Placement::Modules(base.to_string()));
        }
        match s.split_once(':') {
            None if s == "pcu" => Ok(Placement::Pcu),
            Some(("threads", "auto")) => Ok(Placement::ThreadsAuto),
            Some(("threads", n)) => n
                .parse::<NonZeroUsize>()
                .map(Placement::Threads)
                .map_err(|_| format!("placement '{s}': the count must be an integer >= 1 or auto")),
            Some(("processes", n)) => n
                .parse::<NonZeroUsize>()
                .map(Placement::Processes)
                .map_err(|_| format!("placement '{s}': the count must be an integer >= 1")),
            _ => Err(bad()),
        }
    }
}

/// A network cut into connected parts: `part[i]` is PCU `i`'s part. The
/// root's part is 0; parts are numbered in the order of their first PCU.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Parts {
    /// Per PCU (network order), its part.
    pub part: Vec<usize>,
    /// How many parts.
    pub count: usize,
}

impl Parts {
    /// The ports of every PCU of `network` (the network these parts were
    /// made for), in network order, each with its part and its neighbours':
    /// what each worker, whatever its transport, wires, for messages of
    /// `levels` priority levels.
    pub fn wirings(&self, network: &Network, levels: usize) -> Vec<Wiring> {
        let (nodes, parts) = (&network.nodes, &self.part);
        nodes
            .iter()
            .enumerate()
            .map(|(i, node)| Wiring {
                pcu: i,
                parent: node.parent,
                children: node.children.clone(),
                port_in_parent: node.parent.map_or(0, |p| {
                    nodes[p].children.iter().position(|&c| c == i).unwrap_or(0)
                }),
                part: parts[i],
                parent_part: node.parent.map(|p| parts[p]),
                child_parts: node.children.iter().map(|&c| parts[c]).collect(),
                path: PathRole::Plain,
                levels,
            })
            .collect()
    }

    /// `placement` applied to `network` (a placement file's parts are
    /// [`HostPlan::parts`](super::HostPlan::parts)).
    pub fn of(network: &Network, placement: &Placement) -> Parts {
        let n = network.nodes.len();
        match placement {
            Placement::Pcu => Parts {
                part: (0..n).collect(),
                count: n,
            },
            _ => Parts::cut(network, placement.workers(n)),
        }
    }

    /// Cuts `network` into at most `k` connected parts of about `n / k`
    /// PCUs each: bottom-up, a PCU whose not yet cut subtree reaches the
    /// target size starts a part of its own with that subtree. A path from
    /// a tip to the root then crosses a part boundary only where a part
    /// filled up, and a whole branch small enough to fit stays in one part.
    fn cut(network: &Network, k: usize) -> Parts {
        let n = network.nodes.len();
        let target = n.div_ceil(k.max(1));
        // Parents come before children in the network: a reverse walk
        // visits every child before its parent.
        let mut open = vec![1usize; n];
        let mut head = vec![false; n];
        let mut cuts = 0;
        for i in (1..n).rev() {
            if open[i] >= target && cuts + 1 < k {
                head[i] = true;
                cuts += 1;
            } else if let Some(p) = network.nodes[i].parent {
                open[p] += open[i];
            }
        }
        head[0] = true;
        // Each PCU joins its nearest head at or above it; heads are numbered
        // in network order (the root's part is 0).
        let mut part = vec![0usize; n];
        let mut count = 0;
        for i in 0..n {
            part[i] = if head[i] {
                count += 1;
                count - 1
            } else {
                network.nodes[i].parent.map_or(0, |p| part[p])
            };
        }
        Parts { part, count }
    }

    /// The PCUs of part `k`, in network order.
    pub fn pcus(&self, k: usize) -> Vec<usize> {
        (0..self.part.len())
            .filter(|&i| self.part[i] == k)
            .collect()
    }

    /// The size of the largest part.
    pub fn largest(&self) -> usize {
        let mut size = vec![0usize; self.count];
        for &p in &self.part {
            size[p] += 1;
        }
        size.into_iter().max().unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grammar() {
        assert_eq!("pcu".parse(), Ok(Placement::Pcu));
        assert_eq!("threads:auto".parse(), Ok(Placement::ThreadsAuto));
        assert_eq!(
            "threads:3".parse(),
            Ok(Placement::Threads(NonZeroUsize::new(3).unwrap()))
        );
        for bad in [
            "threads:0",
            "threads:-1",
            "threads:",
            "thread:2",
            "",
            "pcu:1",
        ] {
            let e = bad.parse::<Placement>().unwrap_err();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        assert_eq!(
            "robot/hosts.toml".parse(),
            Ok(Placement::Hosts("robot/hosts.toml".into()))
        );
        assert_eq!(
            "modules:right/panda_link0".parse(),
            Ok(Placement::Modules("right/panda_link0".into()))
        );
        for p in [
            "pcu",
            "threads:auto",
            "threads:7",
            "processes:3",
            "a.toml",
            "modules:b:x",
        ] {
            assert_eq!(p.parse::<Placement>().unwrap().to_string(), p);
        }
    }

    /// Every part is connected (each PCU's parent is in its part, but for
    /// the first PCU of a part), there are at most as many as asked, and
    /// their sizes stay within the target.
    #[test]
    fn parts_are_connected_and_balanced() {
        let net = dpik_model::Structure::default_robot().network();
        let n = net.nodes.len();
        for k in 1..=n + 2 {
            let parts = Parts::of(&net, &Placement::Threads(NonZeroUsize::new(k).unwrap()));
            assert!(
                parts.count <= k.min(n) && parts.count >= 1,
                "{k}: {parts:?}"
            );
            assert_eq!(parts.part[0], 0);
            for p in 0..parts.count {
                let mine = parts.pcus(p);
                let heads = mine
                    .iter()
                    .filter(|&&i| net.nodes[i].parent.is_none_or(|q| parts.part[q] != p))
                    .count();
                assert_eq!(heads, 1, "{k}: part {p} = {mine:?} is not connected");
            }
            assert!(parts.largest() <= 2 * n.div_ceil(k), "{k}: {parts:?}");
        }
        assert_eq!(Parts::of(&net, &Placement::Pcu).count, n);
    }
}
