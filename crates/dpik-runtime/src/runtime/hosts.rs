//! A placement file: the parts of the structure and where each runs — a
//! thread of the handle's process, a worker process of the handle's host,
//! or a worker on another host, reached over Zenoh:
//!
//! ```toml
//! # The root's part: every PCU not below another worker's `from`.
//! [[worker]]
//! thread = true
//!
//! # The part from this PCU (a joint's name, or Y:<link>) down.
//! [[worker]]
//! from = "left_shoulder_pitch"
//! process = true
//!
//! [[worker]]
//! from = "right_shoulder_pitch"
//! zenoh = "tcp/192.168.1.11:7447"
//! ```
//!
//! Each `zenoh` endpoint is a `dpik worker --zenoh-listen ENDPOINT` running
//! on that host. The handle connects to every one, gives each its part
//! (its PCUs' wiring and local parameters, never the structure) as the
//! payload of a Zenoh query, and the worker answers once its ports are up.
//! A worker serves one runtime after another, and leaves a runtime whose
//! handle is gone. Edges between the workers of the handle's host take
//! iceoryx2, edges to a worker on another host Zenoh (see
//! [`dpik_transport::mixed`]).

use super::actor::Actor;
use super::options::Options;
use super::process::{start_processes, WorkerSpec, ZenohSide};
use super::spawn::{abandon, groups, name_of, start_threads, Cleanup, Member, Spawned};
use super::worker::Worker;
use crate::error::{Error, Result};
use crate::units::Spec;
use dpik_model::structure::Network;
use dpik_transport::iceoryx2::Iceoryx2;
use dpik_transport::keys::{self, ModuleKey};
use dpik_transport::mixed::{remote_neighbours, Mixed};
use dpik_transport::zenoh::{self as z, Zenoh};
use dpik_transport::{ControlPorts, Op, Sizes, Transport, TransportError, Wiring};
use std::collections::HashMap;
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

/// One worker of a placement file: exactly one of `thread`, `process`,
/// `zenoh` says where it runs.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostWorker {
    /// The PCU at the top of its part (a joint's name, or `Y:<link>`);
    /// `None` for the root's part.
    pub from: Option<String>,
    /// A thread of the handle's process.
    #[serde(default)]
    pub thread: bool,
    /// A `dpik worker` process of the handle's host.
    #[serde(default)]
    pub process: bool,
    /// The Zenoh endpoint of the `dpik worker --zenoh-listen` (on another
    /// host) that runs it.
    pub zenoh: Option<String>,
}

/// Where a part runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Site {
    /// A thread of the handle's process.
    Thread,
    /// A worker process of the handle's host.
    Process,
    /// The worker listening on this Zenoh endpoint.
    Zenoh(String),
    /// The module process of this name, found by discovery (over Zenoh),
    /// on another host (the second string names it): it talks iceoryx2 to
    /// the modules of its host, Zenoh to the others and to the handle.
    Module(String, String),
    /// The module process of this name, found by discovery, on the
    /// handle's host: given its part over Zenoh, it talks iceoryx2 to the
    /// workers of this host.
    LocalModule(String),
}

impl Site {
    /// Whether it runs on another host (reached over Zenoh).
    pub fn remote(&self) -> bool {
        self.host().is_some()
    }

    /// The other host it runs on (`None`: the handle's). A Zenoh worker is
    /// a host of its own; the modules of one host share it.
    pub fn host(&self) -> Option<&str> {
        match self {
            Site::Zenoh(e) => Some(e),
            Site::Module(_, h) => Some(h),
            _ => None,
        }
    }

    /// Whether its worker is given its part over Zenoh (and serves runtime
    /// after runtime).
    fn asked(&self) -> bool {
        matches!(
            self,
            Site::Zenoh(_) | Site::Module(..) | Site::LocalModule(_)
        )
    }

    /// The key its worker takes its parts on.
    fn key(&self) -> String {
        match self {
            Site::Zenoh(e) => keys::worker(e),
            Site::Module(m, _) | Site::LocalModule(m) => keys::module(ModuleKey::Part, m),
            _ => String::new(),
        }
    }

    /// Where it runs, as errors name it.
    fn shown(&self) -> String {
        match self {
            Site::Zenoh(e) => e.clone(),
            Site::Module(m, _) | Site::LocalModule(m) => format!("module {m}"),
            _ => String::new(),
        }
    }
}

impl HostWorker {
    fn site(&self) -> Option<Site> {
        match (self.thread, self.process, &self.zenoh) {
            (true, false, None) => Some(Site::Thread),
            (false, true, None) => Some(Site::Process),
            (false, false, Some(e)) => Some(Site::Zenoh(e.clone())),
            _ => None,
        }
    }
}

impl HostPlan {
    /// Reads a placement file.
    pub fn read(path: &Path) -> Result<HostPlan> {
        let shown = path.display().to_string();
        let text = dpik_model::read_text(path).map_err(|e| Error::Placement {
            placement: shown.clone(),
            reason: format!("cannot read it: {e}"),
        })?;
        let plan: HostPlan = toml::from_str(&text).map_err(|e| Error::Placement {
            placement: shown.clone(),
            reason: e.to_string().trim().replace('\n', " "),
        })?;
        if let Some(k) = plan.workers.iter().position(|w| w.site().is_none()) {
            return Err(Error::Placement {
                placement: shown,
                reason: format!(
                    "worker {k}: give exactly one of `thread = true`, `process = true`, \
                     `zenoh = \"ENDPOINT\"`"
                ),
            });
        }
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

    /// Each PCU's part and each part's site. Parts are numbered in network
    /// order of their top PCU (the root's is 0).
    pub fn parts(&self, network: &Network, shown: &str) -> Result<(Vec<usize>, Vec<Site>)> {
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
        let mut sites = Vec::new();
        for i in 0..n {
            part[i] = match head[i] {
                Some(k) => {
                    // Checked by `read`.
                    sites.push(self.workers[k].site().unwrap_or(Site::Thread));
                    sites.len() - 1
                }
                None => network.nodes[i].parent.map_or(0, |p| part[p]),
            };
        }
        Ok((part, sites))
    }
}

/// What a worker answers when its ports are up.
const READY: &str = "ready";

/// How long a worker on another host may take to come up.
const START: Duration = Duration::from_secs(30);

/// What a placement file started: its workers, the handle's ports, and
/// the Zenoh transport if some worker is on another host.
pub(super) type Started = (Spawned, Option<Arc<Zenoh>>);

/// Starts the workers of a placement file where it says (`sites`, by part),
/// over iceoryx2 on this host and Zenoh to the others; waits until every
/// one is up; then makes the handle's ports. On a failure stops what
/// started (a remote worker leaves when the handle's token goes), cleans
/// up and names the worker.
pub(super) fn spawn_plan(
    network: &Network,
    wirings: Vec<Wiring>,
    params: Vec<Spec>,
    sites: &[Site],
    options: &Options,
) -> Result<Started> {
    let remote: Vec<bool> = sites.iter().map(Site::remote).collect();
    let part: Vec<usize> = wirings.iter().map(|w| w.part).collect();
    let sizes = Sizes::of(&wirings);
    let endpoints: Vec<String> = sites
        .iter()
        .filter_map(|s| match s {
            Site::Zenoh(e) => Some(e.clone()),
            _ => None,
        })
        .collect();
    let mut connect = endpoints.clone();
    connect.extend(options.zenoh_connect.iter().cloned());
    let zenoh = if !sites.iter().any(Site::asked) {
        None
    } else {
        Some((z::open(&options.zenoh_listen, &connect)?, unique_tag()))
    };
    let local = match (remote.iter().all(|&r| r), &zenoh) {
        (true, _) => None,
        (false, None) => Some(Local::Iceoryx2(Arc::new(Iceoryx2::new(&wirings)?))),
        (false, Some((session, tag))) => {
            let zen = Zenoh::new(session.clone(), tag, part.clone(), sizes.parts);
            let ice = Iceoryx2::new(&wirings)?;
            Some(Local::Mixed(Arc::new(Mixed::new(
                ice,
                zen,
                remote.clone(),
                part.clone(),
            ))))
        }
    };
    let ice_tag = local.as_ref().map(|l| l.iceoryx2().tag().to_string());
    let cleanup: Cleanup = match &local {
        Some(Local::Iceoryx2(t)) => {
            let t = t.clone();
            Box::new(move || t.cleanup())
        }
        Some(Local::Mixed(t)) => {
            let t = t.clone();
            Box::new(move || t.cleanup())
        }
        None => Box::new(|| Ok(())),
    };
    let mut groups = groups(wirings, params);
    let asked_groups: Vec<_> = groups
        .iter()
        .filter(|(k, _)| sites[*k].asked())
        .cloned()
        .collect();
    groups.retain(|(k, _)| !sites[*k].asked());
    let stop = Arc::new(AtomicBool::new(false));
    let mut members: Vec<(usize, String, Member)> = Vec::new();
    let result = (|| -> Result<Started> {
        // Asked first: a remote worker makes its ports while those of this
        // host make theirs.
        let (asked, presence, handle_zenoh) = match &zenoh {
            Some((session, tag)) => {
                let t = Arc::new(Zenoh::new(session.clone(), tag, part.clone(), sizes.parts));
                // A module of this host joins the iceoryx2 services.
                let local_side = ice_tag.as_ref().map(|ice| {
                    (
                        ice.clone(),
                        ZenohSide {
                            tag: tag.clone(),
                            connect: connect.clone(),
                            remote: remote.clone(),
                            over_zenoh: false,
                        },
                    )
                });
                let (asked, presence) = ask_all(
                    &t,
                    session,
                    network,
                    asked_groups,
                    sites,
                    (sizes, local_side, &connect),
                    options,
                )?;
                (asked, Some(presence), Some(t))
            }
            None => (Vec::new(), None, None),
        };
        let (asked, names): (Vec<_>, Vec<_>) = asked
            .into_iter()
            .map(|(k, name, answer)| ((k, answer), (k, name)))
            .unzip();
        for (k, name) in names {
            let endpoint = sites[k].shown();
            members.push((k, name, Member::Remote { endpoint }));
        }
        let (threads, processes): (Vec<_>, Vec<_>) = groups
            .into_iter()
            .partition(|(k, _)| sites[*k] == Site::Thread);
        if !threads.is_empty() {
            let threads = threads
                .into_iter()
                .map(|(k, pcus)| {
                    let actors = pcus
                        .into_iter()
                        .map(|(w, p)| Ok((w, p.build()?)))
                        .collect::<Result<Vec<_>>>()?;
                    Ok((k, actors))
                })
                .collect::<Result<Vec<_>>>()?;
            members.extend(match &local {
                Some(Local::Mixed(t)) => start_threads(t, network, threads, options, &stop)?,
                Some(Local::Iceoryx2(t)) => start_threads(t, network, threads, options, &stop)?,
                None => Vec::new(),
            });
        }
        if !processes.is_empty() {
            let specs = processes
                .into_iter()
                .map(|(k, pcus)| {
                    let wirings: Vec<Wiring> = pcus.iter().map(|(w, _)| w.clone()).collect();
                    WorkerSpec {
                        tag: ice_tag.clone().unwrap_or_default(),
                        sizes,
                        part: k,
                        deadline: options.deadline,
                        zenoh: zenoh
                            .as_ref()
                            .filter(|_| remote_neighbours(&wirings, &remote))
                            .map(|(_, tag)| ZenohSide {
                                tag: tag.clone(),
                                connect: connect.clone(),
                                remote: remote.clone(),
                                over_zenoh: false,
                            }),
                        pcus,
                    }
                })
                .collect();
            members.extend(start_processes(network, specs, options)?);
        }
        for (k, answer) in asked {
            answered(answer, k, &sites[k].shown())?;
        }
        let ports = |e: TransportError| Error::Ports {
            pcu: "the handle".into(),
            source: e,
        };
        let control: Box<dyn ControlPorts> = match (&local, &handle_zenoh) {
            (Some(Local::Mixed(t)), _) => Box::new(t.control_ports().map_err(ports)?),
            (Some(Local::Iceoryx2(t)), _) => Box::new(t.control_ports().map_err(ports)?),
            (None, Some(t)) => Box::new(t.control_ports().map_err(ports)?),
            (None, None) => unreachable!("a placement file names at least one worker"),
        };
        members.sort_by_key(|(k, _, _)| *k);
        Ok((
            Spawned {
                control,
                cleanup: Box::new(|| Ok(())),
                members: std::mem::take(&mut members)
                    .into_iter()
                    .map(|(_, n, m)| (n, m))
                    .collect(),
                presence,
            },
            handle_zenoh,
        ))
    })();
    match result {
        Ok((mut spawned, z)) => {
            spawned.cleanup = cleanup;
            Ok((spawned, z))
        }
        Err(e) => {
            abandon(members, &stop);
            let _ = cleanup();
            Err(e)
        }
    }
}

/// The transport of this host's workers.
enum Local {
    Iceoryx2(Arc<Iceoryx2>),
    Mixed(Arc<Mixed>),
}

impl Local {
    fn iceoryx2(&self) -> &Iceoryx2 {
        match self {
            Local::Iceoryx2(t) => t,
            Local::Mixed(t) => t.iceoryx2(),
        }
    }
}

/// An answer still to come from a remote worker.
type Answer = zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>;

/// The remote workers asked (part, name, answer to come) and the handle's
/// liveliness token.
type Asked = (
    Vec<(usize, String, Answer)>,
    zenoh::liveliness::LivelinessToken,
);

/// Gives each remote worker its part (a module of another host with others
/// there: with the tag of that host's iceoryx2 services and the Zenoh
/// endpoints `connect`); returns the answers to wait for and the handle's
/// liveliness token (a worker leaves the runtime when it goes).
fn ask_all(
    t: &Zenoh,
    session: &zenoh::Session,
    network: &Network,
    remote: Vec<(usize, Vec<(Wiring, Spec)>)>,
    sites: &[Site],
    (sizes, local, connect): (Sizes, Option<(String, ZenohSide)>, &[String]),
    options: &Options,
) -> Result<Asked> {
    let handle = session
        .liveliness()
        .declare_token(t.handle_key())
        .wait()
        .map_err(|e| TransportError::Zenoh {
            op: Op::DeclareLivelinessToken,
            key: t.handle_key(),
            message: e.to_string(),
        })?;
    // Per other host with several modules: the tag of its iceoryx2
    // services, and which parts are not on it.
    let mut far: HashMap<&str, (String, Vec<bool>)> = HashMap::new();
    for s in sites {
        let Site::Module(_, host) = s else { continue };
        let on = |s: &Site| matches!(s, Site::Module(_, h) if h == host);
        if far.contains_key(host.as_str()) || sites.iter().filter(|s| on(s)).count() < 2 {
            continue;
        }
        let tag = format!("f{}h{}", t.tag(), far.len());
        far.insert(host, (tag, sites.iter().map(|s| !on(s)).collect()));
    }
    let mut asked = Vec::with_capacity(remote.len());
    for (part, pcus) in remote {
        let endpoint = sites[part].shown();
        let fail = |reason: String| Error::Worker {
            worker: part,
            program: format!("zenoh {endpoint}"),
            reason,
        };
        let name = name_of(network, &pcus);
        let (tag, zenoh) = match (&sites[part], &local) {
            (Site::LocalModule(_), Some((ice, side))) => (ice.clone(), Some(side.clone())),
            // A module of another host with others: iceoryx2 to the modules
            // of its host (services of that host's own tag), Zenoh to the
            // rest and to the handle.
            (Site::Module(_, host), _) if far.contains_key(host.as_str()) => {
                let (ice, remote) = &far[host.as_str()];
                let side = ZenohSide {
                    tag: t.tag().to_string(),
                    connect: connect.to_vec(),
                    remote: remote.clone(),
                    over_zenoh: true,
                };
                (ice.clone(), Some(side))
            }
            _ => (t.tag().to_string(), None),
        };
        let spec = WorkerSpec {
            tag,
            sizes,
            part,
            deadline: options.deadline,
            pcus,
            zenoh,
        };
        let bytes =
            postcard::to_stdvec(&spec).map_err(|e| fail(format!("cannot encode its part: {e}")))?;
        asked.push((
            part,
            name,
            ask(session, &sites[part].key(), bytes).map_err(fail)?,
        ));
    }
    Ok((asked, handle))
}

/// Waits for a remote worker's answer: ready, or why not.
fn answered(answer: Answer, part: usize, endpoint: &str) -> Result<()> {
    let fail = |reason: String| Error::Worker {
        worker: part,
        program: format!("zenoh {endpoint}"),
        reason,
    };
    match answer.recv_timeout(START) {
        Ok(Some(r)) => match r.into_result() {
            Ok(s) if s.payload().to_bytes().as_ref() == READY.as_bytes() => Ok(()),
            Ok(s) => Err(fail(format!(
                "it answered '{}'",
                String::from_utf8_lossy(&s.payload().to_bytes())
            ))),
            Err(e) => Err(fail(
                String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
            )),
        },
        _ => Err(fail(format!("no answer within {} s", START.as_secs()))),
    }
}

/// A tag no other runtime has, on any host: this process, a count, the time.
fn unique_tag() -> String {
    static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("{}-{n}-{nanos}", std::process::id())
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
    let key = keys::worker(listen.first().map_or("", String::as_str));
    serve_on(&session, &key, &AtomicBool::new(false))
}

/// Serves runtimes on `session`, each giving its part as a query on `key`,
/// one after another, until `done` is set (looked at between runtimes);
/// returns then, or on an error.
pub(super) fn serve_on(session: &zenoh::Session, key: &str, done: &AtomicBool) -> Result<()> {
    let key = key.to_string();
    let queryable =
        session
            .declare_queryable(key.clone())
            .wait()
            .map_err(|e| TransportError::Zenoh {
                op: Op::DeclareQueryable,
                key: key.clone(),
                message: e.to_string(),
            })?;
    while !done.load(Ordering::Relaxed) {
        let query = match queryable.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(q)) => q,
            Ok(None) => continue,
            Err(_) => break,
        };
        let bytes = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let spec = match WorkerSpec::decode(&bytes) {
            Ok(s) => s,
            Err(e) => {
                let _ = query.reply_err(e).wait();
                continue;
            }
        };
        let served = match spec.zenoh.clone() {
            // A worker of the handle's host: iceoryx2, and Zenoh to the
            // workers of other hosts; or one of another host, iceoryx2 to
            // the workers of its host, Zenoh to the rest and the handle.
            Some(side) => {
                let t = Zenoh::new(session.clone(), &side.tag, Vec::new(), spec.sizes.parts);
                let alive = session
                    .liveliness()
                    .declare_token(t.alive_key(spec.part))
                    .wait();
                let joined = match side.over_zenoh {
                    true => Iceoryx2::join_far(&spec.tag, spec.sizes),
                    false => Iceoryx2::join(&spec.tag, spec.sizes),
                };
                let tag = spec.tag.clone();
                let served = match joined {
                    Ok(ice) => {
                        let mixed = match side.over_zenoh {
                            true => Mixed::far(ice, t, side.remote),
                            false => Mixed::new(ice, t, side.remote, Vec::new()),
                        };
                        let handle = mixed.zenoh().handle_key();
                        let served = serve_one(session, &key, query, spec, &mixed, handle);
                        drop(mixed);
                        if side.over_zenoh {
                            Iceoryx2::leave(&tag);
                        }
                        served
                    }
                    Err(e) => {
                        let _ = query.reply_err(e.to_string()).wait();
                        Ok(())
                    }
                };
                drop(alive);
                served
            }
            None => {
                let t = Zenoh::new(session.clone(), &spec.tag, Vec::new(), spec.sizes.parts);
                let handle = t.handle_key();
                serve_one(session, &key, query, spec, &t, handle)
            }
        };
        if let Err(e) = served {
            eprintln!("dpik worker: {e}");
        }
    }
    Ok(())
}

/// Makes the ports of the worker `spec` describes on `t`, answers `query`
/// (ready, or why not) and runs the worker until the handle shuts it down
/// or its liveliness token `handle` goes.
fn serve_one<T: Transport>(
    session: &zenoh::Session,
    key: &str,
    query: zenoh::query::Query,
    spec: WorkerSpec,
    t: &T,
    handle: String,
) -> Result<()> {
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
            return Ok(());
        }
    };
    // Leave the runtime when its handle goes (it ended, or its link was cut).
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let gone = session
        .liveliness()
        .declare_subscriber(handle)
        .callback(move |s| {
            if s.kind() == zenoh::sample::SampleKind::Delete {
                flag.store(true, Ordering::Relaxed);
            }
        })
        .wait();
    if query.reply(key.to_string(), READY).wait().is_err() {
        return Ok(());
    }
    drop(query);
    let _ = Worker::new(spec.part, actors, ports, spec.deadline, stop).run();
    drop(gone);
    Ok(())
}
