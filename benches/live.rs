//! What the live view costs the control loop: one recorded tick of the
//! built-in robot (the sequential tick, then the frames, joints and tasks
//! sent to the view) with no viewer, with a viewer that reads everything,
//! and with a viewer that stalls (connected and subscribed, reading
//! nothing). The ticks are velocity ticks (`dt = 0`), which the live view
//! does not pace, so that the cost itself is timed. `scripts/bench` prints
//! the README table.

use criterion::{criterion_group, criterion_main, Criterion};
use dpik::motion::Drive;
use dpik::prelude::*;
use dpik::{Recorded, Recorder, Telemetry};
use std::hint::black_box;
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// A viewer that subscribes to every channel; `reads` says whether it
/// keeps reading.
fn viewer(port: u16, reads: bool, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .expect("url");
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.sdk.v1".parse().expect("header"),
    );
    let (mut ws, _): (WebSocket<MaybeTlsStream<TcpStream>>, _) =
        tungstenite::connect(request).expect("the live view accepts a viewer");
    let channels = loop {
        if let Message::Text(t) = ws.read().expect("read") {
            let v: serde_json::Value = serde_json::from_str(&t).expect("json");
            if v["op"] == "advertise" {
                break v["channels"].as_array().expect("channels").clone();
            }
        }
    };
    let subscriptions: Vec<_> = channels
        .iter()
        .enumerate()
        .map(|(i, c)| serde_json::json!({"id": i, "channelId": c["id"]}))
        .collect();
    let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
    ws.send(Message::Text(subscribe.to_string().into()))
        .expect("subscribe");
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            if reads {
                let _ = ws.read();
            } else {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    })
}

fn live(c: &mut Criterion) {
    let robot = Structure::default_robot();
    let tasks = vec![
        TaskSpec::new("left_hand", Task::of(TaskKind::Pose)),
        TaskSpec::new("right_hand", Task::of(TaskKind::Pose)),
    ];
    let mut exec = Sequential::new(&robot, &tasks, &Damping::default()).expect("executor");
    let q: Vec<f64> = (0..robot.dof()).map(|i| 0.1 + 0.05 * i as f64).collect();
    exec.set_positions(&q).expect("q");
    for i in 0..tasks.len() {
        exec.set_velocity_target(i, &[0.0, 0.0, 0.1, 0.05, 0.0, 0.0])
            .expect("target");
    }
    let mut g = c.benchmark_group("live");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    g.bench_function("tick_alone", |b| {
        b.iter(|| black_box(exec.tick(0.0).expect("tick").gamma))
    });
    for (name, viewer_reads) in [
        ("no_viewer", None),
        ("viewer", Some(true)),
        ("stalled_viewer", Some(false)),
    ] {
        let telemetry = Telemetry::new(&robot, None, Some("127.0.0.1:0")).expect("live view");
        let port = telemetry.live_port().expect("port");
        let mut recorder = Recorder::new(telemetry, &tasks);
        let stop = Arc::new(AtomicBool::new(false));
        let client = viewer_reads.map(|reads| viewer(port, reads, stop.clone()));
        // The server takes the subscription before the timing starts.
        std::thread::sleep(Duration::from_millis(200));
        {
            let mut d = Recorded::new(&mut exec, Some(&mut recorder));
            g.bench_function(name, |b| {
                b.iter(|| {
                    d.tick(0.0).expect("tick");
                    black_box(d.gamma())
                })
            });
        }
        stop.store(true, Ordering::Relaxed);
        recorder.finish().expect("finish");
        if let Some(c) = client {
            let _ = c.join();
        }
    }
    g.finish();
}

criterion_group!(benches, live);
criterion_main!(benches);
