//! What a runtime counts: its ticks' latencies, the periods they missed,
//! the messages each PCU sent; and the [`Stats`] it reports of them.

use super::latency::Latencies;
use super::options::TransportKind;
use super::placement::Placement;
use dpik_core::{Coupled, Down, Up};

/// Per-run statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Stats {
    /// Ticks completed.
    pub ticks: u64,
    /// Tick latency percentiles over the run (µs, to within 1%: counted in
    /// a histogram of constant size): from the handle's start of the tick
    /// to the last PCU's report.
    pub latency_p50_us: f64,
    /// 99th percentile (µs).
    pub latency_p99_us: f64,
    /// Largest (µs).
    pub latency_max_us: f64,
    /// Messages sent per tick, all PCUs (the same every tick).
    pub messages_per_tick: u64,
    /// Bytes sent per tick, all PCUs.
    pub bytes_per_tick: u64,
    /// Per PCU (network order), messages sent per tick: (up, down), a
    /// relative task's coupled messages counted by the way they went.
    pub messages_per_pcu: Vec<(u32, u32)>,
    /// Per PCU, of them, the coupled messages of relative tasks
    /// (ALGORITHM.md §9): (up, down; the coupling pass counted as down).
    pub coupled_per_pcu: Vec<(u32, u32)>,
    /// Up message size (bytes).
    pub up_bytes: usize,
    /// Down message size (bytes).
    pub down_bytes: usize,
    /// Coupled message size (bytes).
    pub coupled_bytes: usize,
    /// Where the PCUs ran.
    pub placement: Placement,
    /// Workers (threads, processes, workers on other hosts).
    pub workers: usize,
    /// The transport between the workers of the handle's host (Zenoh when
    /// every worker is on another host).
    pub transport: TransportKind,
    /// Edges of the structure whose two PCUs share a worker: their messages
    /// are handed over in memory.
    pub edges_in_memory: usize,
    /// Edges between two workers: their messages take a transport.
    pub edges_transported: usize,
    /// Those of them with an end on another host: Zenoh carries them (the
    /// others take `transport`).
    pub edges_over_zenoh: usize,
    /// Ticks with a period (dt > 0) whose latency exceeded it.
    pub missed_periods: u64,
}

/// The counters of a running runtime.
pub(super) struct Counts {
    latencies: Latencies,
    /// Ticks whose latency exceeded their period.
    missed: u64,
    /// Per PCU (network order), messages sent in its last tick: (up, down).
    per_pcu: Vec<(u32, u32)>,
    /// Of them, coupled messages (ALGORITHM.md §9).
    coupled_per_pcu: Vec<(u32, u32)>,
}

impl Counts {
    /// Counters for `pcus` PCUs.
    pub fn new(pcus: usize) -> Counts {
        Counts {
            latencies: Latencies::new(),
            missed: 0,
            per_pcu: vec![(0, 0); pcus],
            coupled_per_pcu: vec![(0, 0); pcus],
        }
    }

    /// A tick of period `dt` (s) took `took`.
    pub fn tick(&mut self, took: std::time::Duration, dt: f64) {
        self.latencies.push(took.as_secs_f64() * 1e6);
        if dt > 0.0 && took.as_secs_f64() > dt {
            self.missed += 1;
        }
    }

    /// PCU `pcu` sent `sent` (up, down) messages in its tick, `coupled` of
    /// them coupled.
    pub fn sent(&mut self, pcu: usize, sent: [u32; 2], coupled: [u32; 2]) {
        self.per_pcu[pcu] = (sent[0], sent[1]);
        self.coupled_per_pcu[pcu] = (coupled[0], coupled[1]);
    }

    /// The latency of the last tick (µs).
    pub fn last_latency_us(&self) -> Option<f64> {
        self.latencies.last()
    }

    /// The statistics of the run so far, of `workers` workers where the
    /// PCUs ran as `placement` says, `transport` between those of the
    /// handle's host; `edges`: the network's edges (between the PCUs' in
    /// memory, between workers, and of them over Zenoh); `levels`: the
    /// network's priority levels (the size of its up and coupled messages).
    pub fn stats(
        &self,
        placement: &Placement,
        workers: usize,
        transport: TransportKind,
        edges: (usize, usize, usize),
        levels: usize,
    ) -> Stats {
        let (up, coupled) = (Up::wire_size(levels), Coupled::wire_size(levels));
        let messages: u64 = self.per_pcu.iter().map(|&(u, d)| u64::from(u + d)).sum();
        let bytes: u64 = (self.per_pcu.iter().zip(&self.coupled_per_pcu))
            .map(|(&(u, d), &(cu, cd))| {
                let size = |n: u32, s: usize| u64::from(n) * s as u64;
                let (u6, d6) = (u.saturating_sub(cu), d.saturating_sub(cd));
                size(u6, up) + size(d6, Down::SIZE) + size(cu + cd, coupled)
            })
            .sum();
        let (edges_in_memory, edges_transported, edges_over_zenoh) = edges;
        Stats {
            ticks: self.latencies.count(),
            latency_p50_us: self.latencies.percentile(0.5),
            latency_p99_us: self.latencies.percentile(0.99),
            latency_max_us: self.latencies.max(),
            messages_per_tick: messages,
            bytes_per_tick: bytes,
            messages_per_pcu: self.per_pcu.clone(),
            coupled_per_pcu: self.coupled_per_pcu.clone(),
            coupled_bytes: coupled,
            up_bytes: up,
            down_bytes: Down::SIZE,
            placement: placement.clone(),
            workers,
            transport,
            edges_in_memory,
            edges_transported,
            edges_over_zenoh,
            missed_periods: self.missed,
        }
    }
}
