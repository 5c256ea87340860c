//! The live view: the recording's channels served over the Foxglove WebSocket protocol
//! (subprotocol `foxglove.websocket.v1`), so the Foxglove app shows the fleet while it drives.
//!
//! The server runs in its own thread ([`LiveServer::spawn`]). The recording's writer thread
//! hands it encoded messages through a bounded queue ([`LiveFeed::send`]); a full queue, or a
//! client whose socket cannot take more, loses messages (counted), and nothing waits. A client
//! that subscribes to `/scene` is sent the scene at once (the map, the bodies, the paths).
//!
//! Implemented: Server Info, Advertise, Subscribe, Unsubscribe, Message Data. Not offered:
//! client publishing, parameters, services, time.
//!
//! Bounded against clients that misbehave: a request is at most [`MAX_REQUEST`] bytes, a
//! client holds one subscription per channel, at most [`MAX_CLIENTS`] are served, and each
//! connection's handshake runs in a thread of its own (at most [`MAX_HANDSHAKES`] at once), so
//! a connection that never completes it stalls nobody.

use super::encode::{Channel, Channels};
use serde_json::{Value, json};
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::Duration;
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Message, WebSocket};

/// The WebSocket subprotocol of the Foxglove protocol, version 1.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Messages queued between the writer and the server before new ones are dropped.
const QUEUE: usize = 65_536;
/// How long the server waits for messages before it looks at its sockets again.
const POLL: Duration = Duration::from_millis(2);
/// How long a new connection may take for its WebSocket handshake.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);
/// Bytes a client's socket may lag behind before its messages are dropped.
const MAX_CLIENT_BACKLOG: usize = 8 << 20;
/// Largest message or frame a client may send, bytes (a subscribe of every channel is ~3 kB).
pub const MAX_REQUEST: usize = 64 << 10;
/// Clients served at once; more are refused.
pub const MAX_CLIENTS: usize = 16;
/// Handshakes under way at once; more connections are refused.
pub const MAX_HANDSHAKES: usize = 4;

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address could not be bound.
    #[error("cannot listen on {0}: {1}")]
    Bind(SocketAddr, #[source] std::io::Error),
    /// The server thread could not be spawned.
    #[error("cannot spawn the live view's thread: {0}")]
    Spawn(#[source] std::io::Error),
}

/// An encoded message for the clients.
struct Outgoing {
    channel: usize,
    time_ns: u64,
    payload: Vec<u8>,
    /// Kept under this key (replacing what the channel kept under it) and sent to every later
    /// subscriber of the channel: the scene's map, bodies and newest paths.
    latch: Option<String>,
}

/// The writer's end of the live view.
pub struct LiveFeed {
    tx: SyncSender<Outgoing>,
    subscriptions: Arc<AtomicUsize>,
    dropped: Arc<AtomicU64>,
}

impl LiveFeed {
    /// True while some client subscribes to some channel (else encoding for it is wasted).
    pub fn wanted(&self) -> bool {
        self.subscriptions.load(Ordering::Relaxed) > 0
    }

    /// Queues `payload` on `channel` at `time_ns`; drops it (counted) when the queue is full.
    pub fn send(&self, channel: Channel, time_ns: u64, payload: &[u8]) {
        self.push(Outgoing { channel: channel.index(), time_ns, payload: payload.to_vec(), latch: None });
    }

    /// Queues a message that every later subscriber of `channel` also gets, in place of the
    /// one queued before under the same `key` (a scene entity's id).
    pub fn latch(&self, channel: Channel, key: &str, time_ns: u64, payload: &[u8]) {
        let latch = Some(key.to_string());
        self.push(Outgoing { channel: channel.index(), time_ns, payload: payload.to_vec(), latch });
    }

    fn push(&self, message: Outgoing) {
        if let Err(TrySendError::Full(_)) = self.tx.try_send(message) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Messages dropped so far, in the queue or at a slow client.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// One connected client.
struct Client {
    ws: WebSocket<TcpStream>,
    peer: SocketAddr,
    /// (subscription id, channel index).
    subscriptions: Vec<(u32, usize)>,
}

/// A connection whose handshake completed (in its own thread), or that failed.
type Handshaken = (SocketAddr, Result<WebSocket<TcpStream>, String>);

/// The server thread's state.
pub struct LiveServer {
    listener: TcpListener,
    advertise: Arc<str>,
    server_info: Arc<str>,
    /// Completed handshakes from their threads, and how many are under way.
    handshaken: (SyncSender<Handshaken>, Receiver<Handshaken>),
    handshakes: usize,
    channels: usize,
    clients: Vec<Client>,
    latched: Vec<Outgoing>,
    subscriptions: Arc<AtomicUsize>,
    dropped: Arc<AtomicU64>,
}

impl LiveServer {
    /// Binds `addr` for the channels of `table`.
    pub fn bind(addr: SocketAddr, table: &Channels) -> Result<Self, LiveError> {
        let listener = TcpListener::bind(addr).map_err(|e| LiveError::Bind(addr, e))?;
        listener.set_nonblocking(true).map_err(|e| LiveError::Bind(addr, e))?;
        let channels: Vec<Value> = table
            .specs
            .iter()
            .enumerate()
            .map(|(i, c)| {
                json!({"id": i as u64 + 1, "topic": c.topic, "encoding": "json", "schemaName": c.schema_name,
                       "schema": c.schema, "schemaEncoding": "jsonschema"})
            })
            .collect();
        let advertise = json!({"op": "advertise", "channels": channels}).to_string();
        let server_info = json!({
            "op": "serverInfo", "name": concat!("formationd ", env!("CARGO_PKG_VERSION")),
            "capabilities": [], "metadata": {}, "sessionId": format!("{}", std::process::id()),
        })
        .to_string();
        Ok(Self {
            listener,
            advertise: advertise.into(),
            server_info: server_info.into(),
            handshaken: std::sync::mpsc::sync_channel(MAX_HANDSHAKES),
            handshakes: 0,
            channels: table.specs.len(),
            clients: Vec::new(),
            latched: Vec::new(),
            subscriptions: Arc::new(AtomicUsize::new(0)),
            dropped: Arc::new(AtomicU64::new(0)),
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Starts the server thread; it serves until the feed is dropped or `stop` is set.
    pub fn spawn(self, stop: Arc<AtomicBool>) -> Result<(LiveFeed, JoinHandle<u64>), LiveError> {
        let (tx, rx) = std::sync::mpsc::sync_channel(QUEUE);
        let feed = LiveFeed { tx, subscriptions: Arc::clone(&self.subscriptions), dropped: Arc::clone(&self.dropped) };
        let handle = std::thread::Builder::new()
            .name("formationd-foxglove".into())
            .spawn(move || self.serve(rx, &stop))
            .map_err(LiveError::Spawn)?;
        Ok((feed, handle))
    }

    /// Serves until the feed is gone; returns the messages dropped.
    fn serve(mut self, rx: Receiver<Outgoing>, stop: &AtomicBool) -> u64 {
        while !stop.load(Ordering::Relaxed) {
            self.accept();
            self.read_requests();
            match rx.recv_timeout(POLL) {
                Ok(first) => {
                    self.dispatch(first);
                    // Whatever else is queued, then one flush per client.
                    for m in rx.try_iter().take(QUEUE) {
                        self.dispatch(m);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            self.flush();
        }
        for c in &mut self.clients {
            let _ = c.ws.close(None);
            let _ = c.ws.flush();
        }
        self.dropped.load(Ordering::Relaxed)
    }

    /// Accepts the waiting connections: each one's handshake, Server Info and Advertise run in
    /// a thread of its own; the clients whose handshake completed join.
    fn accept(&mut self) {
        loop {
            let (stream, peer) = match self.listener.accept() {
                Ok(c) => c,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) => {
                    tracing::warn!("live view: accept failed: {e}");
                    break;
                }
            };
            if self.clients.len() + self.handshakes >= MAX_CLIENTS || self.handshakes >= MAX_HANDSHAKES {
                tracing::warn!(%peer, "live view: refused a connection: {} clients served already", self.clients.len());
                continue;
            }
            let (done, hello) =
                (self.handshaken.0.clone(), [Arc::clone(&self.server_info), Arc::clone(&self.advertise)]);
            let spawned = std::thread::Builder::new().name("formationd-foxglove-handshake".into()).spawn(move || {
                let ws = handshake(stream).and_then(|mut ws| {
                    for text in hello {
                        ws.send(Message::text(text.to_string())).map_err(|e| e.to_string())?;
                    }
                    ws.get_mut().set_nonblocking(true).map_err(|e| e.to_string())?;
                    Ok(ws)
                });
                let _ = done.send((peer, ws));
            });
            match spawned {
                Ok(_) => self.handshakes += 1,
                Err(e) => tracing::warn!(%peer, "live view: refused a connection: no thread for it: {e}"),
            }
        }
        while let Ok((peer, ws)) = self.handshaken.1.try_recv() {
            self.handshakes -= 1;
            match ws {
                Ok(ws) => {
                    tracing::info!(%peer, "live view: client connected");
                    self.clients.push(Client { ws, peer, subscriptions: Vec::new() });
                }
                Err(why) => tracing::warn!(%peer, "live view: refused a connection: {why}"),
            }
        }
    }

    /// Reads every client's requests (Subscribe, Unsubscribe); drops the closed ones.
    fn read_requests(&mut self) {
        let mut i = 0;
        while i < self.clients.len() {
            let mut alive = true;
            loop {
                match self.clients[i].ws.read() {
                    Ok(Message::Text(text)) => self.request(i, text.as_str()),
                    Ok(Message::Close(_)) => {}
                    Ok(_) => {}
                    Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(_) => {
                        alive = false;
                        break;
                    }
                }
            }
            if alive {
                i += 1;
            } else {
                let c = self.clients.swap_remove(i);
                self.subscriptions.fetch_sub(c.subscriptions.len(), Ordering::Relaxed);
                tracing::info!(peer = %c.peer, "live view: client disconnected");
            }
        }
    }

    /// One JSON request of client `i`; unknown or malformed ones get a warning Status.
    fn request(&mut self, i: usize, text: &str) {
        let Ok(v) = serde_json::from_str::<Value>(text) else {
            self.status(i, 1, "not a JSON message");
            return;
        };
        match v["op"].as_str() {
            Some("subscribe") => {
                for s in v["subscriptions"].as_array().map(Vec::as_slice).unwrap_or_default() {
                    let (Some(id), Some(channel)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                        self.status(i, 1, "a subscription needs an id and a channelId");
                        continue;
                    };
                    let (Ok(id), Some(index)) = (u32::try_from(id), (channel as usize).checked_sub(1)) else {
                        self.status(i, 1, "subscription id out of range");
                        continue;
                    };
                    if index >= self.channels {
                        self.status(i, 1, &format!("no channel {channel}"));
                        continue;
                    }
                    if self.clients[i].subscriptions.iter().any(|&(s, _)| s == id) {
                        self.status(i, 1, &format!("subscription id {id} is in use"));
                        continue;
                    }
                    if self.clients[i].subscriptions.iter().any(|&(_, c)| c == index) {
                        self.status(i, 1, &format!("channel {channel} is subscribed already"));
                        continue;
                    }
                    self.clients[i].subscriptions.push((id, index));
                    self.subscriptions.fetch_add(1, Ordering::Relaxed);
                    // The scene so far, to this subscription.
                    let latched: Vec<(u64, Vec<u8>)> = self
                        .latched
                        .iter()
                        .filter(|m| m.channel == index)
                        .map(|m| (m.time_ns, m.payload.clone()))
                        .collect();
                    for (time_ns, payload) in latched {
                        self.send_to(i, id, time_ns, &payload);
                    }
                }
            }
            Some("unsubscribe") => {
                for id in v["subscriptionIds"].as_array().map(Vec::as_slice).unwrap_or_default() {
                    let subs = &mut self.clients[i].subscriptions;
                    let before = subs.len();
                    subs.retain(|&(s, _)| Some(u64::from(s)) != id.as_u64());
                    self.subscriptions.fetch_sub(before - subs.len(), Ordering::Relaxed);
                }
            }
            Some(op) => self.status(i, 1, &format!("{op} is not supported by this server")),
            None => self.status(i, 1, "a message needs an op"),
        }
    }

    /// A Status message to client `i` (0 info, 1 warning, 2 error).
    fn status(&mut self, i: usize, level: u8, message: &str) {
        let text = json!({"op": "status", "level": level, "message": message}).to_string();
        let _ = self.clients[i].ws.write(Message::text(text));
    }

    /// Sends one message to every subscriber of its channel (and keeps it if it latches).
    fn dispatch(&mut self, m: Outgoing) {
        for i in 0..self.clients.len() {
            let subs: Option<u32> =
                self.clients[i].subscriptions.iter().find(|&&(_, c)| c == m.channel).map(|&(id, _)| id);
            if let Some(id) = subs {
                self.send_to(i, id, m.time_ns, &m.payload);
            }
        }
        if let Some(key) = &m.latch {
            self.latched.retain(|l| l.channel != m.channel || l.latch.as_ref() != Some(key));
            self.latched.push(m);
        }
    }

    /// One Message Data frame to subscription `id` of client `i`.
    fn send_to(&mut self, i: usize, id: u32, time_ns: u64, payload: &[u8]) {
        let mut frame = Vec::with_capacity(13 + payload.len());
        frame.push(0x01);
        frame.extend_from_slice(&id.to_le_bytes());
        frame.extend_from_slice(&time_ns.to_le_bytes());
        frame.extend_from_slice(payload);
        match self.clients[i].ws.write(Message::binary(frame)) {
            Ok(()) => {}
            Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => {}
            Err(tungstenite::Error::WriteBufferFull(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
            // Closed: the next read finds it and drops the client.
            Err(_) => {}
        }
    }

    fn flush(&mut self) {
        for c in &mut self.clients {
            let _ = c.ws.flush();
        }
    }
}

/// The WebSocket handshake of a new connection, which must offer [`SUBPROTOCOL`].
fn handshake(stream: TcpStream) -> Result<WebSocket<TcpStream>, String> {
    use tungstenite::handshake::server::{ErrorResponse, Request, Response};
    stream.set_nonblocking(false).map_err(|e| e.to_string())?;
    stream.set_read_timeout(Some(HANDSHAKE_TIMEOUT)).map_err(|e| e.to_string())?;
    stream.set_write_timeout(Some(HANDSHAKE_TIMEOUT)).map_err(|e| e.to_string())?;
    let _ = stream.set_nodelay(true);
    let choose = |request: &Request, mut response: Response| -> Result<Response, ErrorResponse> {
        let offered = request
            .headers()
            .get_all("Sec-WebSocket-Protocol")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .any(|p| p.trim() == SUBPROTOCOL);
        if !offered {
            let mut refusal = ErrorResponse::new(Some(format!("this server speaks {SUBPROTOCOL} only")));
            *refusal.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
            return Err(refusal);
        }
        response.headers_mut().insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().expect("a valid header value"));
        Ok(response)
    };
    let config = WebSocketConfig::default()
        .write_buffer_size(64 << 10)
        .max_write_buffer_size(MAX_CLIENT_BACKLOG)
        .max_message_size(Some(MAX_REQUEST))
        .max_frame_size(Some(MAX_REQUEST));
    let ws = tungstenite::accept_hdr_with_config(stream, choose, Some(config)).map_err(|e| e.to_string())?;
    // The timeouts stay for Server Info and Advertise; the socket then turns non-blocking.
    Ok(ws)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;
    use tungstenite::client::IntoClientRequest;

    /// A live view of a one-robot fleet on a free local port.
    fn serve() -> (SocketAddr, LiveFeed, Arc<AtomicBool>, JoinHandle<u64>) {
        let server = LiveServer::bind("127.0.0.1:0".parse().unwrap(), &Channels::new(&["r".to_string()])).unwrap();
        let addr = server.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let (feed, handle) = server.spawn(Arc::clone(&stop)).unwrap();
        (addr, feed, stop, handle)
    }

    /// A client that offers the subprotocol; its reads time out after 10 s.
    fn connect(addr: SocketAddr) -> Result<WebSocket<TcpStream>, String> {
        let mut request = format!("ws://{addr}").into_client_request().unwrap();
        request.headers_mut().insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().unwrap());
        let stream = TcpStream::connect(addr).map_err(|e| e.to_string())?;
        stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        tungstenite::client(request, stream).map(|(ws, _)| ws).map_err(|e| e.to_string())
    }

    /// The next text message's op (and the message).
    fn next_text(ws: &mut WebSocket<TcpStream>) -> Result<Value, String> {
        loop {
            match ws.read().map_err(|e| e.to_string())? {
                Message::Text(t) => return serde_json::from_str(t.as_str()).map_err(|e| e.to_string()),
                Message::Close(_) => return Err("closed".into()),
                _ => {}
            }
        }
    }

    fn stop(feed: LiveFeed, stop: Arc<AtomicBool>, handle: JoinHandle<u64>) {
        stop.store(true, Ordering::Relaxed);
        drop(feed);
        handle.join().unwrap();
    }

    #[test]
    fn a_connection_that_never_shakes_hands_holds_up_no_one() {
        let (addr, feed, flag, handle) = serve();
        // Connected, silent: its handshake waits up to HANDSHAKE_TIMEOUT for a request.
        let _silent = TcpStream::connect(addr).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let t = Instant::now();
        let mut ws = connect(addr).unwrap();
        assert_eq!(next_text(&mut ws).unwrap()["op"], "serverInfo");
        assert!(t.elapsed() < HANDSHAKE_TIMEOUT / 2, "waited {:?} behind the silent connection", t.elapsed());
        stop(feed, flag, handle);
    }

    #[test]
    fn requests_are_bounded_in_size_and_in_subscriptions() {
        let (addr, feed, flag, handle) = serve();
        let mut ws = connect(addr).unwrap();
        assert_eq!(next_text(&mut ws).unwrap()["op"], "serverInfo");
        assert_eq!(next_text(&mut ws).unwrap()["op"], "advertise");
        // A second subscription of one channel is refused, not silently starved.
        let subscribe = |id: u32| json!({"op": "subscribe", "subscriptions": [{"id": id, "channelId": 2}]}).to_string();
        ws.send(Message::text(subscribe(1))).unwrap();
        ws.send(Message::text(subscribe(2))).unwrap();
        let status = next_text(&mut ws).unwrap();
        assert_eq!(status["op"], "status", "{status}");
        assert!(status["message"].as_str().unwrap().contains("subscribed already"), "{status}");
        // A request beyond MAX_REQUEST closes that client; the server serves the next one.
        let huge = format!(r#"{{"op":"x","a":[{}0]}}"#, "0,".repeat(MAX_REQUEST));
        let _ = ws.send(Message::text(huge));
        let t = Instant::now();
        while next_text(&mut ws).is_ok() {
            assert!(t.elapsed() < Duration::from_secs(10), "the oversized client was kept");
        }
        let mut next = connect(addr).unwrap();
        assert_eq!(next_text(&mut next).unwrap()["op"], "serverInfo");
        stop(feed, flag, handle);
    }

    #[test]
    fn clients_beyond_the_limit_are_refused() {
        let (addr, feed, flag, handle) = serve();
        let mut clients: Vec<WebSocket<TcpStream>> = (0..MAX_CLIENTS).map(|_| connect(addr).unwrap()).collect();
        for ws in &mut clients {
            assert_eq!(next_text(ws).unwrap()["op"], "serverInfo");
        }
        let refused = connect(addr).and_then(|mut ws| next_text(&mut ws).map(|_| ()));
        assert!(refused.is_err(), "client {} was served", MAX_CLIENTS + 1);
        // One leaves: a new one is served.
        let mut gone = clients.pop().unwrap();
        let _ = gone.close(None);
        let _ = gone.flush();
        drop(gone);
        let t = Instant::now();
        loop {
            let served = connect(addr).and_then(|mut ws| next_text(&mut ws));
            if served.is_ok() {
                break;
            }
            assert!(t.elapsed() < Duration::from_secs(10), "no place freed: {served:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
        stop(feed, flag, handle);
    }
}
