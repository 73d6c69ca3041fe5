//! Workers on other hosts, over Zenoh. A placement file names the parts of
//! the structure and the worker that runs each:
//!
//! ```toml
//! # The root's part: every PCU not below another worker's `from`.
//! [[worker]]
//! zenoh = "tcp/192.168.1.10:7447"
//!
//! # The part from this PCU (a joint's name, or Y:<link>) down.
//! [[worker]]
//! from = "left_shoulder_pitch"
//! zenoh = "tcp/192.168.1.11:7447"
//! ```
//!
//! Each `zenoh` endpoint is a `dpik worker --zenoh-listen ENDPOINT` running
//! on that host. The handle connects to every one, gives each its part
//! (its PCUs' wiring and local parameters, never the structure) as the
//! payload of a Zenoh query, and the worker answers once its ports are up.
//! A worker serves one runtime after another, and leaves a runtime whose
//! handle is gone.

use super::actor::Actor;
use super::process::WorkerSpec;
use super::spawn::{Member, Spawned};
use super::worker::Worker;
use crate::error::{Error, Result};
use crate::structure::Network;
use crate::transport::zenoh::{self as z, Zenoh};
use crate::transport::{Sizes, Transport, TransportError, Wiring};
use crate::units::Params;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

/// A placement file: the workers, the root's first.
#[derive(Clone, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostPlan {
    /// The workers.
    #[serde(rename = "worker")]
    pub workers: Vec<HostWorker>,
}

/// One worker of a placement file.
#[derive(Clone, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostWorker {
    /// The PCU at the top of its part (a joint's name, or `Y:<link>`);
    /// `None` for the root's part.
    pub from: Option<String>,
    /// The Zenoh endpoint its `dpik worker --zenoh-listen` listens on.
    pub zenoh: String,
}

impl HostPlan {
    /// Reads a placement file.
    pub fn read(path: &Path) -> Result<HostPlan> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| Error::Placement {
            placement: shown.clone(),
            reason: format!("cannot read it: {e}"),
        })?;
        let plan: HostPlan = toml::from_str(&text).map_err(|e| Error::Placement {
            placement: shown.clone(),
            reason: e.to_string().trim().replace('\n', " "),
        })?;
        let roots = plan.workers.iter().filter(|w| w.from.is_none()).count();
        if roots != 1 {
            return Err(Error::Placement {
                placement: shown,
                reason: format!(
                    "exactly one [[worker]] without `from` runs the root's part; {roots} do"
                ),
            });
        }
        Ok(plan)
    }

    /// Each PCU's part, the count, and each part's endpoint. Parts are
    /// numbered in network order of their top PCU (the root's is 0).
    pub fn parts(&self, network: &Network, shown: &str) -> Result<(Vec<usize>, Vec<String>)> {
        let n = network.nodes.len();
        let mut head: Vec<Option<usize>> = vec![None; n];
        for (k, w) in self.workers.iter().enumerate() {
            let top = match &w.from {
                None => 0,
                Some(name) => network
                    .nodes
                    .iter()
                    .position(|p| &p.name == name)
                    .filter(|&i| i != 0)
                    .ok_or_else(|| Error::Placement {
                        placement: shown.to_string(),
                        reason: format!(
                            "worker {k}: `from = \"{name}\"` names no PCU below the root; the PCUs are: {}",
                            network.nodes[1..]
                                .iter()
                                .map(|p| p.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    })?,
            };
            if head[top].replace(k).is_some() {
                return Err(Error::Placement {
                    placement: shown.to_string(),
                    reason: format!("two workers start at PCU '{}'", network.nodes[top].name),
                });
            }
        }
        let mut part = vec![0usize; n];
        let mut endpoints = Vec::new();
        for i in 0..n {
            part[i] = match head[i] {
                Some(k) => {
                    endpoints.push(self.workers[k].zenoh.clone());
                    endpoints.len() - 1
                }
                None => network.nodes[i].parent.map_or(0, |p| part[p]),
            };
        }
        Ok((part, endpoints))
    }
}

/// The key a worker listening on `endpoint` takes its parts on.
fn worker_key(endpoint: &str) -> String {
    let name: String = endpoint
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("dpik/worker/{name}")
}

/// What a worker answers when its ports are up.
const READY: &str = "ready";

/// How long a worker on another host may take to come up.
const START: Duration = Duration::from_secs(30);

/// Gives each remote worker its part and waits until every one is up; then
/// makes the handle's ports.
pub(super) fn spawn_remote(
    t: Arc<Zenoh>,
    session: &zenoh::Session,
    network: &Network,
    wirings: Vec<Wiring>,
    params: Vec<Params>,
    endpoints: &[String],
    deadline: Duration,
) -> Result<Spawned> {
    let sizes = Sizes::of(&wirings);
    let reports = t.reports()?;
    // The handle's presence: a worker leaves the runtime when it goes.
    let handle = session
        .liveliness()
        .declare_token(t.handle_key())
        .wait()
        .map_err(|e| TransportError::Zenoh {
            op: "declare liveliness token",
            key: t.handle_key(),
            message: e.to_string(),
        })?;
    let mut mine: Vec<Vec<(Wiring, Params)>> = (0..sizes.parts).map(|_| Vec::new()).collect();
    for (w, p) in wirings.into_iter().zip(params) {
        mine[w.part].push((w, p));
    }
    let members = mine
        .iter()
        .enumerate()
        .map(|(k, pcus)| {
            let name = pcus
                .first()
                .map_or_else(String::new, |(w, _)| network.nodes[w.pcu].name.clone());
            (
                name,
                Member::Remote {
                    endpoint: endpoints[k].clone(),
                },
            )
        })
        .collect();
    let mut asked = Vec::with_capacity(sizes.parts);
    for (part, pcus) in mine.into_iter().enumerate() {
        let endpoint = &endpoints[part];
        let fail = |reason: String| Error::Worker {
            worker: part,
            program: format!("zenoh {endpoint}"),
            reason,
        };
        let spec = WorkerSpec {
            tag: t.tag().to_string(),
            sizes,
            part,
            deadline,
            pcus,
        };
        let bytes =
            postcard::to_stdvec(&spec).map_err(|e| fail(format!("cannot encode its part: {e}")))?;
        asked.push((
            part,
            ask(session, &worker_key(endpoint), bytes).map_err(fail)?,
        ));
    }
    for (part, answer) in asked {
        let fail = |reason: String| Error::Worker {
            worker: part,
            program: format!("zenoh {}", endpoints[part]),
            reason,
        };
        match answer.recv_timeout(START) {
            Ok(Some(r)) => match r.into_result() {
                Ok(s) if s.payload().to_bytes().as_ref() == READY.as_bytes() => {}
                Ok(s) => {
                    return Err(fail(format!(
                        "it answered '{}'",
                        String::from_utf8_lossy(&s.payload().to_bytes())
                    )))
                }
                Err(e) => {
                    return Err(fail(
                        String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
                    ))
                }
            },
            _ => return Err(fail(format!("no answer within {} s", START.as_secs()))),
        }
    }
    let control = t.control_with(reports)?;
    Ok(Spawned {
        control: Box::new(control),
        cleanup: Box::new(|| Ok(())),
        members,
        presence: Some(handle),
    })
}

/// Sends `part` to the worker at `key` as the payload of a query, until the
/// worker's queryable is known (a new session learns it within moments);
/// returns the channel its answer comes on.
fn ask(
    session: &zenoh::Session,
    key: &str,
    part: Vec<u8>,
) -> std::result::Result<zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>, String> {
    let until = std::time::Instant::now() + START;
    loop {
        let querier = session
            .declare_querier(key.to_string())
            .timeout(START)
            .wait()
            .map_err(|e| format!("cannot ask it: {e}"))?;
        let known = querier
            .matching_status()
            .wait()
            .map(|m| m.matching())
            .unwrap_or(false);
        if known {
            // From the session: a query lives as long as its querier.
            return session
                .get(key.to_string())
                .payload(part)
                .timeout(START)
                .wait()
                .map_err(|e| format!("cannot ask it: {e}"));
        }
        if std::time::Instant::now() >= until {
            return Err(format!(
                "no worker answers there within {} s (is `dpik worker --zenoh-listen` running?)",
                START.as_secs()
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `dpik worker --zenoh-listen ENDPOINT`: serves runtimes, one after
/// another, each giving it a part; returns only on an error.
pub fn serve(listen: &[String], connect: &[String]) -> Result<()> {
    let session = z::open(listen, connect)?;
    let key = worker_key(listen.first().map_or("", String::as_str));
    let queryable =
        session
            .declare_queryable(key.clone())
            .wait()
            .map_err(|e| TransportError::Zenoh {
                op: "declare queryable",
                key: key.clone(),
                message: e.to_string(),
            })?;
    while let Ok(query) = queryable.recv() {
        let bytes = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let spec: WorkerSpec = match postcard::from_bytes(&bytes) {
            Ok(s) => s,
            Err(e) => {
                let _ = query
                    .reply_err(format!(
                        "its part does not decode ({} bytes): {e}",
                        bytes.len()
                    ))
                    .wait();
                continue;
            }
        };
        let t = Zenoh::new(session.clone(), &spec.tag, Vec::new(), spec.sizes.parts);
        let wirings: Vec<Wiring> = spec.pcus.iter().map(|(w, _)| w.clone()).collect();
        let made = t
            .worker_ports(spec.part, &wirings)
            .map_err(Error::from)
            .and_then(|ports| {
                let actors = spec
                    .pcus
                    .into_iter()
                    .map(|(w, p)| Ok(Actor::new(p.build()?, w, spec.deadline)))
                    .collect::<Result<Vec<_>>>()?;
                Ok((ports, actors))
            });
        let (ports, actors) = match made {
            Ok(m) => m,
            Err(e) => {
                let _ = query.reply_err(e.to_string()).wait();
                continue;
            }
        };
        // Leave the runtime when its handle goes (it ended, or its link was cut).
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let gone = session
            .liveliness()
            .declare_subscriber(t.handle_key())
            .callback(move |s| {
                if s.kind() == zenoh::sample::SampleKind::Delete {
                    flag.store(true, Ordering::Relaxed);
                }
            })
            .wait();
        if query.reply(key.clone(), READY).wait().is_err() {
            continue;
        }
        drop(query);
        let _ = Worker::new(spec.part, actors, ports, spec.deadline, stop).run();
        drop(gone);
    }
    Ok(())
}
