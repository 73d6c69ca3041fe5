//! The live view as a Foxglove user sees it: `dpik run --live` serves the
//! Foxglove WebSocket protocol; a client connects, subscribes to `/tf` and
//! receives one message per tick, with every link's frame.

mod common;

use base64::Engine;
use common::mcap_log::{descriptor, to_json};
use prost_reflect::DynamicMessage;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

#[test]
fn a_viewer_receives_every_tick_on_tf() {
    let panda = common::robots_dir().join("panda_description/urdf/panda.urdf");
    let mut child = Command::new(env!("CARGO_BIN_EXE_dpik"))
        .args([
            "run",
            panda.to_str().unwrap(),
            "--task",
            "panda_hand_tcp:pose",
            "--track",
            "panda_hand_tcp:circle:0.05,0.5,0,1,0",
            "--ticks",
            "10000000",
            "--transport",
            "sequential",
            "--live",
            "127.0.0.1:0",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The port the server bound, from the line it prints.
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut url = None;
    let mut line = String::new();
    while out.read_line(&mut line).unwrap() > 0 {
        if let Some(u) = line.split_whitespace().find(|w| w.starts_with("ws://")) {
            url = Some(u.to_string());
            break;
        }
        line.clear();
    }
    let url = url.expect("the program prints the live view's address");
    // Keep reading the program's output so that it never blocks on a pipe.
    std::thread::spawn(move || {
        let mut sink = String::new();
        while out.read_line(&mut sink).unwrap_or(0) > 0 {
            sink.clear();
        }
    });

    let mut request = url.as_str().into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::connect(request).expect("the live view accepts a client");
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut tf = None;
    while tf.is_none() {
        assert!(Instant::now() < deadline, "no /tf advertised");
        if let Message::Text(t) = ws.read().unwrap() {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                tf = v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["topic"] == "/tf")
                    .cloned();
            }
        }
    }
    let tf = tf.unwrap();
    assert_eq!(tf["encoding"], "protobuf");
    assert_eq!(tf["schemaName"], "foxglove.FrameTransforms");
    let schema = base64::engine::general_purpose::STANDARD
        .decode(tf["schema"].as_str().unwrap())
        .unwrap();
    let d = descriptor("foxglove.FrameTransforms", &schema);
    let subscribe = serde_json::json!({"op": "subscribe",
        "subscriptions": [{"id": 7, "channelId": tf["id"]}]});
    ws.send(Message::Text(subscribe.to_string().into()))
        .unwrap();

    let robot = dpik::Structure::from_urdf_file(&panda).unwrap();
    let mut links: Vec<String> = robot.links().iter().map(|l| l.name.clone()).collect();
    links.retain(|l| l != robot.root_link());
    links.sort();
    let mut times = Vec::new();
    while times.len() < 300 {
        assert!(Instant::now() < deadline, "too few /tf messages");
        let Message::Binary(b) = ws.read().unwrap() else {
            continue;
        };
        assert_eq!(b[0], 1, "message data");
        assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
        times.push(u64::from_le_bytes(b[5..13].try_into().unwrap()));
        let m = to_json(&DynamicMessage::decode(d.clone(), &b[13..]).unwrap());
        let mut frames: Vec<String> = m["transforms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["child_frame_id"].as_str().unwrap().to_string())
            .collect();
        frames.sort();
        assert_eq!(frames, links, "every link's frame");
    }
    // One message per tick, none dropped: log times one period (1 ms) apart.
    for w in times.windows(2) {
        let step = w[1] - w[0];
        assert!((999_999..=1_000_001).contains(&step), "{step} ns");
    }
    drop(ws);
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "interrupted");
}
