//! Waiting on more than one transport at once: a worker whose neighbours
//! are reached over iceoryx2 and over Zenoh sleeps on both, by polling the
//! file descriptor of each (the iceoryx2 listener's socket; an eventfd that
//! Zenoh's receiving callback rings).

use std::collections::VecDeque;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::Mutex;
use std::time::Duration;

/// An eventfd: rung from any thread, polled as a file descriptor.
#[derive(Debug)]
pub(crate) struct Doorbell(OwnedFd);

impl Doorbell {
    pub fn new() -> std::io::Result<Doorbell> {
        // SAFETY: eventfd takes no pointers; a non-negative result is a new
        // descriptor that only this value owns.
        let fd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: fd is a new, open descriptor owned by nobody else.
        Ok(Doorbell(unsafe { OwnedFd::from_raw_fd(fd) }))
    }

    /// Makes the descriptor readable (until `clear`).
    pub fn ring(&self) {
        let one: u64 = 1;
        // SAFETY: writes 8 bytes from a live u64 to an eventfd. A full
        // counter (2^64 − 2 rings never cleared) cannot happen; the bell is
        // readable then anyway.
        unsafe { libc::write(self.0.as_raw_fd(), (&one as *const u64).cast(), 8) };
    }

    /// Makes the descriptor unreadable again.
    pub fn clear(&self) {
        let mut count: u64 = 0;
        // SAFETY: reads at most 8 bytes into a live u64; non-blocking.
        unsafe { libc::read(self.0.as_raw_fd(), (&mut count as *mut u64).cast(), 8) };
    }

    pub fn fd(&self) -> RawFd {
        self.0.as_raw_fd()
    }
}

/// What a receiving callback queues for a worker (or the handle) to take,
/// and the bell it rings.
#[derive(Debug)]
pub(crate) struct Inbox {
    queue: Mutex<VecDeque<Vec<u8>>>,
    pub bell: Doorbell,
}

impl Inbox {
    pub fn new() -> std::io::Result<Inbox> {
        Ok(Inbox {
            queue: Mutex::new(VecDeque::new()),
            bell: Doorbell::new()?,
        })
    }

    /// Queues one sample's bytes and rings (from the receiving thread).
    pub fn put(&self, bytes: Vec<u8>) {
        self.queue
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push_back(bytes);
        self.bell.ring();
    }

    /// Everything queued, oldest first. The bell is cleared first: what is
    /// queued after it rings again.
    pub fn take(&self) -> VecDeque<Vec<u8>> {
        self.bell.clear();
        std::mem::take(&mut *self.queue.lock().unwrap_or_else(|p| p.into_inner()))
    }
}

/// Blocks until one of `fds` is readable or `timeout` passes. A signal that
/// cuts the wait short (Ctrl-C, which the program handles) is a wake-up
/// with nothing new.
pub(crate) fn wait_any(fds: &[RawFd], timeout: Duration) -> std::io::Result<()> {
    let mut polled: Vec<libc::pollfd> = fds
        .iter()
        .map(|&fd| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ms = timeout.as_millis().min(i32::MAX as u128) as libc::c_int;
    // SAFETY: `polled` is a live array of `polled.len()` pollfd.
    let r = unsafe { libc::poll(polled.as_mut_ptr(), polled.len() as libc::nfds_t, ms) };
    if r < 0 {
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn an_inbox_wakes_its_poller_and_keeps_the_order() {
        let inbox = std::sync::Arc::new(Inbox::new().unwrap());
        let start = Instant::now();
        wait_any(&[inbox.bell.fd()], Duration::from_millis(20)).unwrap();
        assert!(
            start.elapsed() >= Duration::from_millis(15),
            "woke with nothing"
        );
        let sender = inbox.clone();
        let t = std::thread::spawn(move || {
            for i in 0..3u8 {
                sender.put(vec![i]);
            }
        });
        t.join().unwrap();
        wait_any(&[inbox.bell.fd()], Duration::from_secs(5)).unwrap();
        let got: Vec<Vec<u8>> = inbox.take().into_iter().collect();
        assert_eq!(got, vec![vec![0], vec![1], vec![2]]);
        // Taken and cleared: the next wait sleeps its timeout.
        let start = Instant::now();
        wait_any(&[inbox.bell.fd()], Duration::from_millis(20)).unwrap();
        assert!(start.elapsed() >= Duration::from_millis(15));
        assert!(inbox.take().is_empty());
    }
}
