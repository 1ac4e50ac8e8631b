//! The live view's front door: every Foxglove client connects, whichever name of the protocol it
//! offers.
//!
//! The Foxglove SDK (0.30.3, `src/websocket/handshake.rs`) accepts only the subprotocols
//! `foxglove.sdk.v1` and `foxglove.sdk.v1.1`, and answers a client that offers only the classic
//! `foxglove.websocket.v1` (the default of `@foxglove/ws-protocol`'s FoxgloveClient, Lichtblick,
//! older Foxglove apps) with HTTP 400. The messages of `foxglove.sdk.v1` are those of
//! `foxglove.websocket.v1` (inline schemas in `advertise`): only the name differs. So the SDK
//! listens on a loopback port of its own, and this front, on the address the user asked for,
//! hands each connection through; for a client that offers the classic name and neither of the
//! SDK's, it renames the offer in the upgrade request and the choice in the answer, and copies
//! the frames after that untouched. A patched SDK would be the other way; it would mean carrying
//! a fork of a 48 000-line crate for one match arm.
//!
//! The front also keeps what the SDK would lose in silence. The SDK queues 1024 messages per
//! client and drops the oldest, saying only a throttled INFO line (five unpaced lockstep runs
//! with a client subscribed to every channel lost 17.1, 10.4, 0, 37.5 and 7.3 % of their
//! messages). The front reads the SDK's frames as they come, so that queue stays short, and
//! holds them for its client within the launch file's `visualization.live_buffer_mb`; when a client reads slower than the
//! run sends, the oldest message data frames go first (never a text or control frame), counted
//! per topic ([`LiveMeter`]: summary.json's `foxglove`, a `warning` event) and said to the client
//! itself in a `status` message of the protocol, which Foxglove shows as a notice.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::io::{ErrorKind, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
pub use results::{LiveFigures, TopicCount};

/// The classic name of the protocol.
pub const CLASSIC: &str = "foxglove.websocket.v1";
/// The names the SDK accepts.
const SDK: [&str; 2] = ["foxglove.sdk.v1", "foxglove.sdk.v1.1"];
/// The name a classic offer is renamed to.
const SDK_V1: &str = "foxglove.sdk.v1";
/// The longest upgrade request or answer head taken (browsers send well under 2 KB).
const MAX_HEAD_BYTES: usize = 16 * 1024;
/// A client that has not sent its upgrade request by then is dropped.
const HEAD_TIMEOUT: Duration = Duration::from_secs(5);
/// Frames written to a client at a time, out of its buffer.
const WRITE_BATCH_BYTES: usize = 256 * 1024;
/// The largest frame taken from the SDK (a scene or a terrain mesh is well under it).
const MAX_FRAME_BYTES: u64 = 64 * 1024 * 1024;
/// The largest frame taken from a client: its requests are small JSON (subscribe lists), and a
/// client must not make the supervisor hold 64 MB for it.
const MAX_CLIENT_FRAME_BYTES: u64 = 1024 * 1024;
/// A client is told of its losses (and the run's events say them) at most this often.
const NOTICE_EVERY: Duration = Duration::from_secs(1);
/// The protocol's binary opcode of a message's data (server to client).
const OP_MESSAGE_DATA: u8 = 0x01;

/// What the live clients were sent and lost, per topic; and the losses not yet said.
#[derive(Default)]
pub struct LiveMeter {
    inner: Mutex<MeterInner>,
}

#[derive(Default)]
struct MeterInner {
    clients: u64,
    topics: BTreeMap<String, TopicCount>,
    warnings: Vec<String>,
}

impl LiveMeter {
    fn lock(&self) -> MutexGuard<'_, MeterInner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Adds messages per topic to one of the topics' counts.
    fn count(&self, per_topic: BTreeMap<String, u64>, of: fn(&mut TopicCount) -> &mut u64) {
        let mut m = self.lock();
        for (topic, n) in per_topic {
            *of(m.topics.entry(topic).or_default()) += n;
        }
    }

    /// The losses said since the last call, for the run's events.
    pub fn take_warnings(&self) -> Vec<String> {
        std::mem::take(&mut self.lock().warnings)
    }

    pub fn figures(&self) -> LiveFigures {
        let m = self.lock();
        LiveFigures {
            clients: m.clients,
            sent: m.topics.values().map(|t| t.sent).sum(),
            dropped: m.topics.values().map(|t| t.dropped).sum(),
            topics: m.topics.clone(),
        }
    }
}

/// The front: accepts on the user's address, hands through to the SDK's.
pub struct Front {
    pub addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Each connection's client socket and thread, to end them with the run.
    links: Links,
}

/// Each connection's client socket and the thread that serves it.
type Links = Arc<Mutex<Vec<(TcpStream, std::thread::JoinHandle<()>)>>>;

/// How long the front lets its clients take what it still holds for them when the run ends.
const END_GRACE: Duration = Duration::from_secs(1);

impl Front {
    /// Listens on `addr` (port 0: the kernel picks one) and hands each connection to `backend`,
    /// holding at most `buffer_bytes` for each client.
    pub fn start(
        addr: SocketAddr,
        backend: SocketAddr,
        meter: Arc<LiveMeter>,
        buffer_bytes: usize,
    ) -> Result<Self> {
        let listener =
            TcpListener::bind(addr).with_context(|| format!("listening for Foxglove on {addr}"))?;
        let addr = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let links: Links = Arc::default();
        let (stopping, registry) = (stop.clone(), links.clone());
        let thread = std::thread::Builder::new()
            .name("foxglove-front".into())
            .spawn(move || {
                for client in listener.incoming() {
                    if stopping.load(Ordering::Relaxed) {
                        break;
                    }
                    let Ok(client) = client else { continue };
                    let Ok(handle) = client.try_clone() else {
                        continue;
                    };
                    let meter = meter.clone();
                    let Ok(thread) = std::thread::Builder::new()
                        .name("foxglove-client".into())
                        .spawn(move || {
                            if let Err(e) = hand_through(client, backend, &meter, buffer_bytes) {
                                tracing::info!("Foxglove client dropped at its handshake: {e:#}");
                            }
                        })
                    else {
                        continue;
                    };
                    let mut links = registry.lock().unwrap_or_else(|e| e.into_inner());
                    links.retain(|(_, t)| !t.is_finished());
                    links.push((handle, thread));
                }
            })?;
        Ok(Self {
            addr,
            stop,
            thread: Some(thread),
            links,
        })
    }
}

impl Drop for Front {
    /// Called once the SDK's server has stopped: each client takes what is still held for it
    /// within [`END_GRACE`], then its socket is shut and the rest counted as dropped, so the
    /// meter is final when this returns.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Wakes the accept.
        let _ = TcpStream::connect_timeout(&self.addr, Duration::from_millis(200));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let links = std::mem::take(&mut *self.links.lock().unwrap_or_else(|e| e.into_inner()));
        let end = Instant::now() + END_GRACE;
        for (client, thread) in links {
            while !thread.is_finished() && Instant::now() < end {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = client.shutdown(Shutdown::Both);
            let _ = thread.join();
        }
    }
}

/// One connection: the upgrade request (renamed if classic), the answer (renamed back), then
/// the frames both ways: the client's as they come, the server's through the client's buffer.
fn hand_through(
    mut client: TcpStream,
    backend: SocketAddr,
    meter: &Arc<LiveMeter>,
    buffer_bytes: usize,
) -> Result<()> {
    client.set_nodelay(true)?;
    client.set_read_timeout(Some(HEAD_TIMEOUT))?;
    let (request, client_rest) = read_head(&mut client).context("reading the upgrade request")?;
    let (request, classic) = rename_offer(&request);
    let mut server = TcpStream::connect(backend).context("connecting to the SDK's server")?;
    server.set_nodelay(true)?;
    server.write_all(request.as_bytes())?;
    let (answer, server_rest) = read_head(&mut server).context("reading the SDK's answer")?;
    let upgraded = answer.starts_with("HTTP/1.1 101");
    let answer = if classic {
        rename_choice(&answer)
    } else {
        answer
    };
    client.write_all(answer.as_bytes())?;
    if !upgraded {
        // Refused (no subprotocol of the protocol's at all): the SDK's answer says why.
        client.write_all(&server_rest)?;
        return Ok(());
    }
    client.set_read_timeout(None)?;
    meter.lock().clients += 1;
    let peer = client
        .peer_addr()
        .map_or_else(|_| "?".to_owned(), |a| a.to_string());
    let link = Arc::new(Link::new(buffer_bytes));
    let up = {
        let (link, mut from, mut to) = (link.clone(), client.try_clone()?, server.try_clone()?);
        std::thread::Builder::new()
            .name("foxglove-up".into())
            .spawn(move || {
                let mut from = std::io::Cursor::new(client_rest).chain(&mut from);
                while let Ok(frame) = Frame::read_at_most(&mut from, MAX_CLIENT_FRAME_BYTES) {
                    link.on_client_frame(&frame);
                    if to.write_all(&frame.raw).is_err() {
                        break;
                    }
                }
                // The client left (its close frame, or its socket's end): what is held for it
                // is not lost, nobody wants it.
                link.lock().client_left = true;
                let _ = to.shutdown(Shutdown::Both);
                link.close();
            })?
    };
    let down = {
        let (link, mut from) = (link.clone(), server.try_clone()?);
        let (meter, peer) = (meter.clone(), peer.clone());
        std::thread::Builder::new()
            .name("foxglove-down".into())
            .spawn(move || {
                let mut from = std::io::Cursor::new(server_rest).chain(&mut from);
                // The run's events say a loss when it happens (the client hears of it with
                // its next frames, which may come after the run has ended).
                let mut warned: Option<Instant> = None;
                while let Ok(frame) = Frame::read(&mut from) {
                    let dropped = link.push(frame);
                    if !dropped.is_empty() && warned.is_none_or(|t| t.elapsed() >= NOTICE_EVERY) {
                        warned = Some(Instant::now());
                        meter.lock().warnings.push(format!(
                            "live client {peer} reads slower than the run sends: dropping {} (the record keeps every message; try --pace 1)",
                            dropped.join(", ")
                        ));
                    }
                }
                link.close();
            })?
    };
    link.write_to(&mut client, meter, &peer);
    let _ = client.shutdown(Shutdown::Both);
    let _ = server.shutdown(Shutdown::Both);
    let _ = up.join();
    let _ = down.join();
    Ok(())
}

/// One WebSocket frame as it came (header and payload, masked if it was), and what the front
/// reads of it.
struct Frame {
    raw: Vec<u8>,
    fin: bool,
    opcode: u8,
    payload_at: usize,
    mask: Option<[u8; 4]>,
}

impl Frame {
    const TEXT: u8 = 0x1;
    const BINARY: u8 = 0x2;
    const CLOSE: u8 = 0x8;

    fn read(r: &mut impl Read) -> std::io::Result<Frame> {
        Self::read_at_most(r, MAX_FRAME_BYTES)
    }

    fn read_at_most(r: &mut impl Read, max_bytes: u64) -> std::io::Result<Frame> {
        let mut raw = vec![0u8; 2];
        r.read_exact(&mut raw)?;
        let (fin, opcode) = (raw[0] & 0x80 != 0, raw[0] & 0x0f);
        let masked = raw[1] & 0x80 != 0;
        let len = match raw[1] & 0x7f {
            126 => {
                let mut b = [0u8; 2];
                r.read_exact(&mut b)?;
                raw.extend_from_slice(&b);
                u64::from(u16::from_be_bytes(b))
            }
            127 => {
                let mut b = [0u8; 8];
                r.read_exact(&mut b)?;
                raw.extend_from_slice(&b);
                u64::from_be_bytes(b)
            }
            n => u64::from(n),
        };
        if len > max_bytes {
            return Err(std::io::Error::new(
                ErrorKind::InvalidData,
                format!("a frame of {len} bytes, over {max_bytes}"),
            ));
        }
        let mask = if masked {
            let mut m = [0u8; 4];
            r.read_exact(&mut m)?;
            raw.extend_from_slice(&m);
            Some(m)
        } else {
            None
        };
        let payload_at = raw.len();
        raw.resize(payload_at + len as usize, 0);
        r.read_exact(&mut raw[payload_at..])?;
        Ok(Frame {
            raw,
            fin,
            opcode,
            payload_at,
            mask,
        })
    }

    /// The payload, unmasked.
    fn payload(&self) -> std::borrow::Cow<'_, [u8]> {
        let p = &self.raw[self.payload_at..];
        match self.mask {
            None => p.into(),
            Some(m) => p
                .iter()
                .enumerate()
                .map(|(i, b)| b ^ m[i % 4])
                .collect::<Vec<_>>()
                .into(),
        }
    }

    /// A whole text frame's JSON.
    fn json(&self) -> Option<serde_json::Value> {
        (self.fin && self.opcode == Self::TEXT)
            .then(|| serde_json::from_slice(&self.payload()).ok())
            .flatten()
    }

    /// The subscription a server's message-data frame is of; None for any other frame (which
    /// is never dropped).
    fn message_subscription(&self) -> Option<u32> {
        let p = &self.raw[self.payload_at..];
        (self.fin && self.opcode == Self::BINARY && self.mask.is_none())
            .then_some(())
            .and_then(|()| (p.first() == Some(&OP_MESSAGE_DATA)).then_some(()))
            .and_then(|()| p.get(1..5))
            .and_then(|b| b.try_into().ok())
            .map(u32::from_le_bytes)
    }

    /// A server text frame (unmasked) of the protocol's `status` op.
    fn status_warning(message: &str) -> Vec<u8> {
        let text = serde_json::json!({
            "op": "status",
            "level": 1,
            "message": message,
            "id": "quadvmc-live-drops",
        })
        .to_string();
        let mut raw = vec![0x80 | Self::TEXT];
        match text.len() {
            n if n < 126 => raw.push(n as u8),
            n if n <= usize::from(u16::MAX) => {
                raw.push(126);
                raw.extend_from_slice(&(n as u16).to_be_bytes());
            }
            n => {
                raw.push(127);
                raw.extend_from_slice(&(n as u64).to_be_bytes());
            }
        }
        raw.extend_from_slice(text.as_bytes());
        raw
    }
}

/// One client's link: the topics of its subscriptions, and the server's frames held for it.
struct Link {
    state: Mutex<LinkState>,
    ready: Condvar,
    /// What is held at most, bytes.
    buffer_bytes: usize,
}

#[derive(Default)]
struct LinkState {
    /// channel id → topic, from the server's `advertise`.
    topics: HashMap<u64, String>,
    /// subscription id → channel id, from the client's `subscribe`.
    subscriptions: HashMap<u32, u64>,
    /// The frames held, each message data frame with its topic as it was when it came (the
    /// run's end unadvertises the channels while their last frames are still held).
    held: VecDeque<(Frame, Option<String>)>,
    held_bytes: usize,
    /// Dropped since the client was last told, per topic.
    unsaid: BTreeMap<String, u64>,
    closed: bool,
    /// The client closed its side: frames not written to it then are not counted as lost.
    client_left: bool,
}

impl LinkState {
    fn topic_of(&self, subscription: u32) -> String {
        self.subscriptions
            .get(&subscription)
            .and_then(|c| self.topics.get(c))
            .cloned()
            .unwrap_or_else(|| format!("subscription {subscription}"))
    }
}

impl Link {
    fn new(buffer_bytes: usize) -> Self {
        Self {
            state: Mutex::default(),
            ready: Condvar::new(),
            buffer_bytes,
        }
    }

    fn lock(&self) -> MutexGuard<'_, LinkState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    fn on_client_frame(&self, frame: &Frame) {
        if frame.opcode == Frame::CLOSE {
            self.lock().client_left = true;
        }
        let Some(op) = frame.json() else { return };
        let mut s = self.lock();
        match op["op"].as_str() {
            Some("subscribe") => {
                for sub in op["subscriptions"].as_array().into_iter().flatten() {
                    if let (Some(id), Some(channel)) =
                        (sub["id"].as_u64(), sub["channelId"].as_u64())
                        && let Ok(id) = u32::try_from(id)
                    {
                        s.subscriptions.insert(id, channel);
                    }
                }
            }
            Some("unsubscribe") => {
                for id in op["subscriptionIds"].as_array().into_iter().flatten() {
                    if let Some(id) = id.as_u64().and_then(|i| u32::try_from(i).ok()) {
                        s.subscriptions.remove(&id);
                    }
                }
            }
            _ => {}
        }
    }

    /// Holds a server frame for the client; the oldest message data goes when the buffer is
    /// full. Returns the topics it dropped messages of.
    fn push(&self, frame: Frame) -> Vec<String> {
        let mut s = self.lock();
        // An `unadvertise` is not taken: the SDK sends it on its control queue, which can
        // overtake the channel's last messages on its data queue, and a context never gives a
        // channel id twice.
        if let Some(op) = frame.json()
            && op["op"] == "advertise"
        {
            for ch in op["channels"].as_array().into_iter().flatten() {
                if let (Some(id), Some(topic)) = (ch["id"].as_u64(), ch["topic"].as_str()) {
                    s.topics.insert(id, topic.to_owned());
                }
            }
        }
        s.held_bytes += frame.raw.len();
        let topic = frame.message_subscription().map(|sub| s.topic_of(sub));
        s.held.push_back((frame, topic));
        let mut topics = Vec::new();
        while s.held_bytes > self.buffer_bytes {
            let Some(i) = s.held.iter().position(|(_, topic)| topic.is_some()) else {
                break;
            };
            let Some((dropped, topic)) = s.held.remove(i) else {
                break;
            };
            s.held_bytes -= dropped.raw.len();
            if let Some(topic) = topic {
                if !topics.contains(&topic) {
                    topics.push(topic.clone());
                }
                *s.unsaid.entry(topic).or_default() += 1;
            }
        }
        drop(s);
        self.ready.notify_one();
        topics
    }

    /// Writes the held frames to the client until either side closes; tells it of its losses
    /// (counted in the meter) at most every [`NOTICE_EVERY`].
    fn write_to(&self, client: &mut TcpStream, meter: &LiveMeter, peer: &str) {
        let mut last_notice: Option<Instant> = None;
        loop {
            let (frames, unsaid) = {
                let mut s = self.lock();
                while s.held.is_empty() && !s.closed {
                    s = self.ready.wait(s).unwrap_or_else(|e| e.into_inner());
                }
                if s.held.is_empty() && s.closed {
                    break;
                }
                let due = last_notice.is_none_or(|t| t.elapsed() >= NOTICE_EVERY);
                let unsaid = if due && !s.unsaid.is_empty() {
                    std::mem::take(&mut s.unsaid)
                } else {
                    BTreeMap::new()
                };
                // A batch at a time: what the reader takes in meanwhile stays within the buffer.
                let mut frames = Vec::new();
                let mut batch_bytes = 0;
                while batch_bytes < WRITE_BATCH_BYTES
                    && let Some((f, topic)) = s.held.pop_front()
                {
                    s.held_bytes -= f.raw.len();
                    batch_bytes += f.raw.len();
                    frames.push((f, topic));
                }
                (frames, unsaid)
            };
            if !unsaid.is_empty() {
                last_notice = Some(Instant::now());
                let said = unsaid
                    .iter()
                    .map(|(topic, n)| format!("{n} of {topic}"))
                    .collect::<Vec<_>>()
                    .join(", ");
                let message = format!(
                    "live client {peer} reads slower than the run sends: dropped {said} (the record keeps every message; try --pace 1)"
                );
                meter.count(unsaid, |c| &mut c.dropped);
                if client.write_all(&Frame::status_warning(&message)).is_err() {
                    self.give_back(frames);
                    break;
                }
            }
            let mut sent: BTreeMap<String, u64> = BTreeMap::new();
            let mut frames = frames.into_iter();
            let mut failed = false;
            while let Some((frame, topic)) = frames.next() {
                if client.write_all(&frame.raw).is_err() {
                    // Not written: held again, so the link's end counts it with the rest.
                    self.give_back(std::iter::once((frame, topic)).chain(frames).collect());
                    failed = true;
                    break;
                }
                if let Some(topic) = topic {
                    *sent.entry(topic).or_default() += 1;
                }
            }
            meter.count(sent, |c| &mut c.sent);
            if failed {
                break;
            }
        }
        // What the client never got when the link ends is lost too, and counted.
        let mut s = self.lock();
        s.closed = true;
        let mut lost = std::mem::take(&mut s.unsaid);
        let held = std::mem::take(&mut s.held);
        if !s.client_left {
            for topic in held.into_iter().filter_map(|(_, topic)| topic) {
                *lost.entry(topic).or_default() += 1;
            }
        }
        drop(s);
        meter.count(lost, |c| &mut c.dropped);
    }

    /// Puts frames taken for writing back at the front of what is held, in order.
    fn give_back(&self, frames: Vec<(Frame, Option<String>)>) {
        let mut s = self.lock();
        for held in frames.into_iter().rev() {
            s.held_bytes += held.0.raw.len();
            s.held.push_front(held);
        }
    }
}

/// An HTTP head (through its blank line) as text, and the bytes read past it.
fn read_head(stream: &mut TcpStream) -> Result<(String, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        if let Some(end) = find(&buf, b"\r\n\r\n") {
            let rest = buf.split_off(end + 4);
            let head = String::from_utf8(buf).context("a head that is not UTF-8")?;
            return Ok((head, rest));
        }
        anyhow::ensure!(
            buf.len() <= MAX_HEAD_BYTES,
            "a head over {MAX_HEAD_BYTES} bytes"
        );
        match stream.read(&mut chunk) {
            Ok(0) => anyhow::bail!("closed before the end of its head"),
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

fn is_protocol_header(line: &str) -> Option<&str> {
    let (name, value) = line.split_once(':')?;
    name.trim()
        .eq_ignore_ascii_case("sec-websocket-protocol")
        .then_some(value)
}

/// The request with a classic-only offer renamed to the SDK's name, and whether it was.
fn rename_offer(request: &str) -> (String, bool) {
    let offered: Vec<&str> = request
        .split("\r\n")
        .filter_map(is_protocol_header)
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .collect();
    let classic = offered.contains(&CLASSIC) && !offered.iter().any(|o| SDK.contains(o));
    if !classic {
        return (request.to_owned(), false);
    }
    let renamed = request
        .split("\r\n")
        .map(|line| match is_protocol_header(line) {
            Some(_) => format!("Sec-WebSocket-Protocol: {SDK_V1}"),
            None => line.to_owned(),
        })
        .collect::<Vec<_>>()
        .join("\r\n");
    (renamed, true)
}

/// The SDK's answer with its choice renamed back to the classic name.
fn rename_choice(answer: &str) -> String {
    answer
        .split("\r\n")
        .map(|line| match is_protocol_header(line) {
            Some(v) if v.trim() == SDK_V1 => format!("Sec-WebSocket-Protocol: {CLASSIC}"),
            _ => line.to_owned(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(offer: &str) -> String {
        format!(
            "GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nsec-websocket-protocol: {offer}\r\n\r\n"
        )
    }

    #[test]
    fn a_classic_only_offer_is_renamed_to_the_sdks_name() {
        let (r, classic) = rename_offer(&request(CLASSIC));
        assert!(classic);
        assert!(
            r.contains("Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n"),
            "{r}"
        );
        assert!(!r.contains(CLASSIC));
        assert!(r.ends_with("\r\n\r\n"));
    }

    #[test]
    fn an_offer_naming_the_sdk_is_left_alone() {
        for offer in [
            "foxglove.sdk.v1",
            "foxglove.websocket.v1, foxglove.sdk.v1",
            "foxglove.sdk.v1.1,foxglove.websocket.v1",
        ] {
            let original = request(offer);
            assert_eq!(
                rename_offer(&original),
                (original.clone(), false),
                "{offer}"
            );
        }
    }

    #[test]
    fn a_request_without_the_header_is_left_for_the_sdk_to_refuse() {
        let original = "GET / HTTP/1.1\r\nHost: x\r\n\r\n".to_owned();
        assert_eq!(rename_offer(&original), (original.clone(), false));
    }

    #[test]
    fn a_client_frame_over_its_limit_is_refused_before_it_is_read() {
        // A masked text frame that says it holds 2 MiB, and holds nothing.
        let mut header = vec![0x81, 0x80 | 127];
        header.extend_from_slice(&(2u64 << 20).to_be_bytes());
        header.extend_from_slice(&[1, 2, 3, 4]);
        let read = Frame::read_at_most(&mut header.as_slice(), MAX_CLIENT_FRAME_BYTES);
        assert!(read.is_err_and(|e| e.kind() == ErrorKind::InvalidData));
    }

    #[test]
    fn the_answer_names_the_classic_protocol_back() {
        let answer = "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\nSec-WebSocket-Accept: abc\r\n\r\n";
        let back = rename_choice(answer);
        assert!(back.contains("Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n"));
        assert!(back.contains("Sec-WebSocket-Accept: abc\r\n"));
    }

    fn text_frame(text: &str, mask: Option<[u8; 4]>) -> Vec<u8> {
        let mut raw = vec![
            0x81,
            text.len() as u8 | if mask.is_some() { 0x80 } else { 0 },
        ];
        match mask {
            Some(m) => {
                raw.extend_from_slice(&m);
                raw.extend(text.bytes().enumerate().map(|(i, b)| b ^ m[i % 4]));
            }
            None => raw.extend_from_slice(text.as_bytes()),
        }
        raw
    }

    fn message_data(subscription: u32, payload_bytes: usize) -> Vec<u8> {
        let mut p = vec![OP_MESSAGE_DATA];
        p.extend_from_slice(&subscription.to_le_bytes());
        p.extend_from_slice(&0u64.to_le_bytes());
        p.resize(13 + payload_bytes, 7);
        let mut raw = vec![0x82, 126];
        raw.extend_from_slice(&(p.len() as u16).to_be_bytes());
        raw.extend(p);
        raw
    }

    /// A backend that answers the upgrade, advertises a channel, takes one client frame, then
    /// sends `messages` message data frames on the client's subscription and closes.
    fn backend(messages: usize) -> (SocketAddr, std::thread::JoinHandle<(String, String)>) {
        let backend = TcpListener::bind("127.0.0.1:0").expect("backend");
        let addr = backend.local_addr().expect("addr");
        let thread = std::thread::spawn(move || {
            let (mut s, _) = backend.accept().expect("accept");
            let (head, _) = read_head(&mut s).expect("head");
            s.write_all(b"HTTP/1.1 101 Switching Protocols\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n")
                .expect("answer");
            let advertise = r#"{"op":"advertise","channels":[{"id":5,"topic":"/t"}]}"#;
            s.write_all(&text_frame(advertise, None))
                .expect("advertise");
            let frame = Frame::read(&mut s).expect("the client's frame");
            let got = String::from_utf8(frame.payload().into_owned()).expect("text");
            for _ in 0..messages {
                s.write_all(&message_data(9, 60_000)).expect("data");
            }
            (head, got)
        });
        (addr, thread)
    }

    /// The launch file's default, 8 MB.
    const BUFFER_BYTES: usize = 8 * 1024 * 1024;

    fn front_to(backend: SocketAddr) -> (Front, Arc<LiveMeter>) {
        let meter = Arc::new(LiveMeter::default());
        let addr = "127.0.0.1:0".parse().expect("addr");
        let front = Front::start(addr, backend, meter.clone(), BUFFER_BYTES).expect("front");
        (front, meter)
    }

    /// Through real sockets: the renamed request reaches the backend, the client's masked
    /// frame reaches it whole, the frames come back, and every one is counted as sent.
    #[test]
    fn a_connection_is_handed_through_frame_by_frame_and_counted() {
        let (backend_addr, server) = backend(20);
        let (front, meter) = front_to(backend_addr);
        let mut c = TcpStream::connect(front.addr).expect("connect");
        c.write_all(request(CLASSIC).as_bytes()).expect("request");
        let (answer, rest) = read_head(&mut c).expect("answer");
        assert!(
            answer.contains("Sec-WebSocket-Protocol: foxglove.websocket.v1"),
            "{answer}"
        );
        let mut from = std::io::Cursor::new(rest).chain(c.try_clone().expect("clone"));
        let advertise = Frame::read(&mut from).expect("advertise");
        assert!(advertise.json().is_some_and(|j| j["op"] == "advertise"));
        let subscribe = r#"{"op":"subscribe","subscriptions":[{"id":9,"channelId":5}]}"#;
        c.write_all(&text_frame(subscribe, Some([1, 2, 3, 4])))
            .expect("subscribe");
        let mut got = 0;
        while let Ok(f) = Frame::read(&mut from) {
            assert_eq!(f.message_subscription(), Some(9));
            got += 1;
        }
        assert_eq!(got, 20);
        let (head, client_frame) = server.join().expect("server");
        assert!(
            head.contains("Sec-WebSocket-Protocol: foxglove.sdk.v1"),
            "{head}"
        );
        assert_eq!(client_frame, subscribe);
        drop(front);
        let figures = meter.figures();
        assert_eq!(figures.clients, 1);
        assert_eq!(
            figures.topics["/t"],
            TopicCount {
                sent: 20,
                dropped: 0
            }
        );
    }

    /// A client that reads nothing: the front holds what its buffer takes, drops the oldest
    /// message data beyond it, and counts every message as sent or dropped.
    #[test]
    fn a_client_that_does_not_read_loses_the_oldest_messages_and_they_are_counted() {
        let messages = 4 * BUFFER_BYTES / 60_000;
        let (backend_addr, server) = backend(messages);
        let (front, meter) = front_to(backend_addr);
        let mut c = TcpStream::connect(front.addr).expect("connect");
        c.write_all(request("foxglove.sdk.v1").as_bytes())
            .expect("request");
        let (_, rest) = read_head(&mut c).expect("answer");
        let subscribe = r#"{"op":"subscribe","subscriptions":[{"id":9,"channelId":5}]}"#;
        c.write_all(&text_frame(subscribe, Some([9, 9, 9, 9])))
            .expect("subscribe");
        server.join().expect("server");
        // Now read it all: the advertise, a status notice, and what the buffer kept.
        let mut from = std::io::Cursor::new(rest).chain(c.try_clone().expect("clone"));
        let (mut data, mut notices) = (0, 0);
        while let Ok(f) = Frame::read(&mut from) {
            match (f.message_subscription(), f.json()) {
                (Some(_), _) => data += 1,
                (None, Some(j)) if j["op"] == "status" => notices += 1,
                _ => {}
            }
        }
        drop(front);
        let figures = meter.figures();
        let t = figures.topics["/t"];
        assert!(t.dropped > 0, "{t:?}");
        assert_eq!(t.sent, data);
        assert_eq!(t.sent + t.dropped, messages as u64, "{t:?}");
        assert!(notices >= 1);
        assert!(!meter.take_warnings().is_empty());
    }
}
