//! `netdelay --queue N --delay-ms D`: holds every packet netfilter queues to NFQUEUE `N` for `D`
//! ms, then lets it go, in order — a link's delay where the kernel has no netem (the tests'
//! second host, `tests/tests/common/remote.rs`). Prints `netdelay ready` once bound; when its
//! stdin closes it lets every held packet go and exits.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, Instant};

use nfq::{Queue, Verdict};

/// The kernel's queue of packets waiting for a verdict: ~50 ms of a remote planner's link is a
/// few hundred packets; more are dropped, as a full netem queue drops them.
const QUEUE_MAX_LEN: u32 = 10_000;

struct Args {
    queue: u16,
    delay: Duration,
}

fn args() -> Result<Args, String> {
    let usage = "usage: netdelay --queue N --delay-ms D";
    let mut queue = None;
    let mut delay_ms = None;
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or(usage)?;
        match flag.as_str() {
            "--queue" => queue = Some(value.parse().map_err(|e| format!("--queue {value}: {e}"))?),
            "--delay-ms" => {
                delay_ms = Some(
                    value
                        .parse::<u64>()
                        .map_err(|e| format!("--delay-ms {value}: {e}"))?,
                )
            }
            _ => return Err(format!("{flag}: unknown; {usage}")),
        }
    }
    Ok(Args {
        queue: queue.ok_or(usage)?,
        delay: Duration::from_millis(delay_ms.ok_or(usage)?),
    })
}

/// Opens the queue's netlink socket and finds its descriptor (the crate keeps it to itself,
/// and this process waits on it and on stdin): the lowest free one when it opens, checked to
/// be a netfilter netlink socket.
fn open() -> Result<(Queue, RawFd), String> {
    let probe = std::fs::File::open("/dev/null").map_err(|e| format!("/dev/null: {e}"))?;
    let fd = probe.as_raw_fd();
    drop(probe);
    let queue = Queue::open().map_err(|e| format!("the netfilter queue socket: {e}"))?;
    let option = |name| {
        let mut value: libc::c_int = 0;
        let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
        // SAFETY: getsockopt(2) into a c_int of its size.
        let r = unsafe {
            libc::getsockopt(
                fd,
                libc::SOL_SOCKET,
                name,
                (&raw mut value).cast(),
                &raw mut len,
            )
        };
        (r == 0).then_some(value)
    };
    match (option(libc::SO_DOMAIN), option(libc::SO_PROTOCOL)) {
        (Some(libc::AF_NETLINK), Some(libc::NETLINK_NETFILTER)) => Ok((queue, fd)),
        other => Err(format!(
            "descriptor {fd} is not the queue's socket ({other:?})"
        )),
    }
}

fn run(args: &Args) -> Result<(), String> {
    let (mut queue, fd) = open()?;
    let n = args.queue;
    queue
        .bind(n)
        .map_err(|e| format!("binding queue {n} (root?): {e}"))?;
    queue
        .set_copy_range(n, 0)
        .and_then(|()| queue.set_queue_max_len(n, QUEUE_MAX_LEN))
        .map_err(|e| format!("configuring queue {n}: {e}"))?;
    queue.set_nonblocking(true);
    println!("netdelay ready");
    std::io::stdout().flush().map_err(|e| e.to_string())?;
    let mut held: VecDeque<(Instant, nfq::Message)> = VecDeque::new();
    let mut stdin = std::io::stdin();
    loop {
        let now = Instant::now();
        // Every packet due goes, in the order it came.
        while held.front().is_some_and(|(due, _)| *due <= now) {
            if let Some((_, mut m)) = held.pop_front() {
                m.set_verdict(Verdict::Accept);
                queue.verdict(m).map_err(|e| format!("a verdict: {e}"))?;
            }
        }
        let timeout_ms = held.front().map_or(-1, |(due, _)| {
            // Rounded up: a packet goes at its time or within a millisecond after.
            due.saturating_duration_since(now)
                .as_micros()
                .div_ceil(1000) as libc::c_int
        });
        let mut fds = [
            libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: 0,
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        // SAFETY: poll(2) on two pollfds of this array.
        if unsafe { libc::poll(fds.as_mut_ptr(), 2, timeout_ms) } < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(format!("poll: {e}"));
        }
        if fds[1].revents != 0 {
            let mut buf = [0u8; 64];
            if matches!(stdin.read(&mut buf), Ok(0) | Err(_)) {
                // Told to go: the held packets go now rather than be dropped with the queue.
                for (_, mut m) in held.drain(..) {
                    m.set_verdict(Verdict::Accept);
                    queue.verdict(m).map_err(|e| format!("a verdict: {e}"))?;
                }
                return Ok(());
            }
        }
        if fds[0].revents != 0 {
            let arrived = Instant::now();
            loop {
                match queue.recv() {
                    Ok(m) => held.push_back((arrived + args.delay, m)),
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(e) => return Err(format!("receiving from queue {n}: {e}")),
                }
            }
        }
    }
}

fn main() -> std::process::ExitCode {
    match args().and_then(|a| run(&a)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("netdelay: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
