//! Worker processes (`processes:N`): spawned `dpik worker` binaries given
//! only their part. A worker killed, stalled or never ready is detected within
//! the deadline and named; the handle reaps its workers and leaves no file.
//! (Bit-for-bit equality with the sequential executor on processes is in
//! `runtime.rs`, with the other placements.)

mod common;
use common::*;
use dpik::prelude::*;
use dpik::Error;
use std::num::NonZeroUsize;
use std::time::Duration;

fn processes(n: usize) -> Placement {
    Placement::Processes(NonZeroUsize::new(n).unwrap())
}

fn options(n: usize, deadline: Duration) -> Options {
    Options {
        placement: processes(n),
        deadline,
        worker_program: Some(worker_program()),
        ..Options::default()
    }
}

/// The processes whose parent is this process (zombies included).
fn children() -> Vec<u32> {
    let me = std::process::id().to_string();
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .ok()
                .and_then(|s| {
                    let ppid = s.rsplit_once(')')?.1.split_whitespace().nth(1)?.to_string();
                    Some(ppid == me)
                })
                .unwrap_or(false)
        })
        .collect()
}

fn left_behind() -> Vec<std::path::PathBuf> {
    dpik::transport::iceoryx2::resources_of_this_process()
}

/// A worker process that dies (SIGKILL) or stalls (SIGSTOP) mid-run: the
/// next tick fails within the deadline naming the worker, its process and
/// its first silent PCU; every joint commands zero velocity; closing reaps
/// every worker (a stopped one is killed) and removes every file.
#[test]
fn a_killed_or_stopped_worker_is_named_within_the_deadline_and_nothing_is_left() {
    let _serial = serial();
    let s = Structure::default_robot();
    let (tasks, refs) = pose_tasks(&s, &["left_hand", "right_hand"], 7);
    for (signal, state) in [
        (libc::SIGKILL, "killed by signal 9"),
        (libc::SIGSTOP, "is stopped"),
    ] {
        let deadline = Duration::from_millis(500);
        let mut rt =
            Runtime::new(&s, &tasks, &Damping::Uniform(1e-3), options(2, deadline)).unwrap();
        let pids = rt.worker_pids();
        assert_eq!(pids.len(), 2);
        // The second worker: the part without the root.
        let at = format!("process {}", pids[1]);
        let slack = Duration::from_millis(500);
        lose_worker(
            &mut rt,
            &refs,
            1,
            pids[1] as i32,
            signal,
            (&at, state),
            deadline,
            slack,
        );
        rt.close().unwrap();
        assert!(children().is_empty(), "not reaped: {:?}", children());
        assert!(left_behind().is_empty(), "left: {:?}", left_behind());
    }
}

#[test]
fn twenty_multi_process_runtimes_in_a_loop_leave_no_process_and_no_file() {
    let _serial = serial();
    let s = Structure::default_robot();
    let tasks = pose_specs(&["left_hand"]);
    for k in 0..20 {
        let mut rt = Runtime::new(
            &s,
            &tasks,
            &Damping::Uniform(1e-3),
            options(2 + k % 3, Duration::from_secs(5)),
        )
        .unwrap();
        rt.tick(0.0).unwrap();
        rt.close().unwrap();
    }
    assert!(children().is_empty(), "not reaped: {:?}", children());
    assert!(left_behind().is_empty(), "left: {:?}", left_behind());
}

#[test]
fn a_worker_program_that_cannot_start_or_is_not_a_worker_is_named() {
    let _serial = serial();
    let s = Structure::default_robot();
    for (program, says) in [
        (
            vec!["/nonexistent/dpik".into(), "worker".into()],
            "cannot start it",
        ),
        // `true` reads nothing and ends without saying it is ready.
        (vec!["true".into()], "ended before it was ready"),
        // A program that reads its part, then answers something else (reading
        // first: one that ends before it is given its part is the case above).
        (
            vec![
                "sh".into(),
                "-c".into(),
                "cat >/dev/null; echo hello".into(),
            ],
            "said 'hello' instead of 'ready'",
        ),
    ] {
        let o = Options {
            worker_program: Some(program),
            ..options(2, Duration::from_secs(1))
        };
        let e = Runtime::new(&s, &[], &Damping::default(), o).err().unwrap();
        assert!(
            matches!(e, Error::Worker { .. }) && e.to_string().contains(says),
            "{e}"
        );
        assert!(children().is_empty(), "not reaped: {:?}", children());
        assert!(left_behind().is_empty(), "left: {:?}", left_behind());
    }
    let o = Options {
        transport: TransportKind::InProcess,
        ..options(2, Duration::from_secs(1))
    };
    let e = Runtime::new(&s, &[], &Damping::default(), o).err().unwrap();
    assert!(matches!(e, Error::Placement { .. }), "{e}");
    let o = Options {
        transport: TransportKind::Zenoh,
        ..Options::default()
    };
    let e = Runtime::new(&s, &[], &Damping::default(), o).err().unwrap();
    assert!(
        matches!(e, Error::Placement { .. }) && e.to_string().contains("FILE.toml"),
        "{e}"
    );
}

#[test]
fn a_worker_given_garbage_says_what_is_wrong() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dpik"))
        .arg("worker")
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("does not decode (0 bytes)"), "{err}");
}
