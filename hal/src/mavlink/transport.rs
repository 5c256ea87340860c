//! One MAVLink endpoint behind a URL, read with a short timeout from an I/O thread.
//!
//! - `udpin:HOST:PORT` binds and serves every peer that talks to it (the mavlink crate's own
//!   `udpin` answers only the last sender, which breaks a link shared by several vehicles or a
//!   simulator with several clients); peers silent for [`PEER_TIMEOUT_NS`] are dropped.
//! - `udpout:HOST:PORT` and `udpbcast:HOST:PORT` send to that address and accept datagrams
//!   from anyone.
//! - `tcpout:HOST:PORT` connects with a timeout; `tcpin:HOST:PORT` listens and accepts one
//!   client without blocking the caller; `serial:PORT:BAUD` opens a serial port. These use the
//!   mavlink crate's connections.
//!
//! MAVLink 1 and 2 are accepted, MAVLink 2 is sent. Frames that fail to decode (unknown message,
//! unknown enum value) are counted and skipped, never fatal.

use crate::clock::{now_ns, sleep_until_ns};
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{Connectable, MavConnection, MavHeader, MavlinkVersion};
use std::collections::VecDeque;
use std::io::{self, ErrorKind};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::time::Duration;

/// A `udpin` peer that sent nothing for this long no longer gets our messages, ns.
pub const PEER_TIMEOUT_NS: u64 = 15_000_000_000;
/// Most `udpin` peers served at once; beyond that the longest-silent one is replaced.
pub const MAX_PEERS: usize = 16;
/// Timeout of a `tcpout` connection attempt.
pub const TCP_CONNECT_TIMEOUT: Duration = Duration::from_secs(1);

/// Why an endpoint could not be opened or used.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The URL is malformed or uses an unknown scheme.
    #[error("MAVLink URL `{url}`: {reason}")]
    Url {
        /// The URL.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The endpoint could not be opened (address, bind, connect, serial port).
    #[error("cannot open MAVLink endpoint `{url}`: {source}")]
    Open {
        /// The URL.
        url: String,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// The open endpoint failed (peer closed the TCP stream, serial port gone).
    #[error("MAVLink endpoint `{url}` failed: {reason}")]
    Broken {
        /// The URL.
        url: String,
        /// What failed.
        reason: String,
    },
}

/// A parsed endpoint URL.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EndpointUrl {
    /// Bind `HOST:PORT`, serve every peer.
    UdpIn(String),
    /// Send to `HOST:PORT`.
    UdpOut(String),
    /// Broadcast to `HOST:PORT`.
    UdpBroadcast(String),
    /// Listen on `HOST:PORT` for one TCP client.
    TcpIn(String),
    /// Connect to `HOST:PORT`.
    TcpOut(String),
    /// Serial port and baud rate.
    Serial {
        /// Device path.
        port: String,
        /// Baud rate.
        baud: u32,
    },
}

impl EndpointUrl {
    /// Parses `udpin:`, `udpout:`, `udpbcast:`, `tcpin:`, `tcpout:` (`HOST:PORT`) and
    /// `serial:PORT:BAUD` URLs. Addresses are resolved when the endpoint is opened.
    pub fn parse(url: &str) -> Result<Self, TransportError> {
        let bad = |reason: &str| TransportError::Url { url: url.to_string(), reason: reason.to_string() };
        let (scheme, rest) = url.split_once(':').ok_or_else(|| bad("expected SCHEME:ADDRESS"))?;
        let host_port = || -> Result<String, TransportError> {
            let (host, port) = rest.rsplit_once(':').ok_or_else(|| bad("expected HOST:PORT"))?;
            if host.is_empty() {
                return Err(bad("empty host"));
            }
            port.parse::<u16>().map_err(|_| bad("bad port"))?;
            Ok(rest.to_string())
        };
        match scheme {
            "udpin" => Ok(Self::UdpIn(host_port()?)),
            "udpout" => Ok(Self::UdpOut(host_port()?)),
            "udpbcast" => Ok(Self::UdpBroadcast(host_port()?)),
            "tcpin" => Ok(Self::TcpIn(host_port()?)),
            "tcpout" => Ok(Self::TcpOut(host_port()?)),
            "serial" => {
                let (port, baud) = rest.rsplit_once(':').ok_or_else(|| bad("expected serial:PORT:BAUD"))?;
                if port.is_empty() {
                    return Err(bad("empty serial port"));
                }
                match baud.parse::<u32>() {
                    Ok(baud) if baud > 0 => Ok(Self::Serial { port: port.to_string(), baud }),
                    _ => Err(bad("bad baud rate")),
                }
            }
            _ => Err(bad("unknown scheme (use udpin, udpout, udpbcast, tcpin, tcpout or serial)")),
        }
    }
}

/// One received message.
#[derive(Debug, Clone)]
pub struct Received {
    /// Its header (sender system and component).
    pub header: MavHeader,
    /// The message.
    pub message: MavMessage,
}

/// What arrived so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EndpointStats {
    /// Messages decoded.
    pub received: u64,
    /// Frames that did not decode (unknown message or enum value, bad payload).
    pub undecodable: u64,
    /// Messages sent (once per message, whatever the number of peers).
    pub sent: u64,
}

#[derive(Debug, Clone, Copy)]
struct Peer {
    addr: SocketAddr,
    last_seen_ns: u64,
}

type Conn = mavlink::Connection<MavMessage>;

enum Kind {
    Udp { socket: UdpSocket, fixed: Option<SocketAddr>, peers: Vec<Peer> },
    TcpListen { listener: TcpListener },
    Stream { conn: Box<Conn>, serial: bool },
}

/// An open MAVLink endpoint.
pub struct Endpoint {
    url: String,
    kind: Kind,
    poll: Duration,
    sequence: u8,
    buf: Vec<u8>,
    out: Vec<u8>,
    queue: VecDeque<Received>,
    stats: EndpointStats,
}

impl std::fmt::Debug for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Endpoint").field("url", &self.url).field("stats", &self.stats).finish()
    }
}

fn resolve(url: &str, host_port: &str) -> Result<SocketAddr, TransportError> {
    let open = |source| TransportError::Open { url: url.to_string(), source };
    host_port
        .to_socket_addrs()
        .map_err(open)?
        .next()
        .ok_or_else(|| open(io::Error::new(ErrorKind::NotFound, "address does not resolve")))
}

fn is_timeout(e: &io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted)
}

fn stream_conn(url: &str, stream: TcpStream, poll: Duration) -> Result<Kind, TransportError> {
    let open = |source| TransportError::Open { url: url.to_string(), source };
    stream.set_nonblocking(false).map_err(open)?;
    stream.set_read_timeout(Some(poll)).map_err(open)?;
    stream.set_nodelay(true).map_err(open)?;
    let mut conn = mavlink::TcpConfig::from_stream(stream).map_err(open)?.connect::<MavMessage>().map_err(open)?;
    conn.set_protocol_version(MavlinkVersion::V2);
    conn.set_allow_recv_any_version(true);
    Ok(Kind::Stream { conn: Box::new(conn), serial: false })
}

impl Endpoint {
    /// Opens `url`. Receiving waits at most `poll` (a few milliseconds) for a message.
    /// `tcpin` returns at once and accepts its client later, inside [`Endpoint::recv`].
    pub fn open(url: &str, poll: Duration) -> Result<Self, TransportError> {
        let parsed = EndpointUrl::parse(url)?;
        let poll = poll.max(Duration::from_millis(1));
        let open = |source| TransportError::Open { url: url.to_string(), source };
        let udp = |socket: UdpSocket, fixed: Option<SocketAddr>| -> Result<Kind, TransportError> {
            socket.set_read_timeout(Some(poll)).map_err(open)?;
            Ok(Kind::Udp { socket, fixed, peers: Vec::with_capacity(MAX_PEERS) })
        };
        let any = |peer: &SocketAddr| -> SocketAddr {
            if peer.is_ipv4() { SocketAddr::from(([0, 0, 0, 0], 0)) } else { SocketAddr::from(([0u16; 8], 0)) }
        };
        let kind = match &parsed {
            EndpointUrl::UdpIn(hp) => udp(UdpSocket::bind(resolve(url, hp)?).map_err(open)?, None)?,
            EndpointUrl::UdpOut(hp) => {
                let peer = resolve(url, hp)?;
                udp(UdpSocket::bind(any(&peer)).map_err(open)?, Some(peer))?
            }
            EndpointUrl::UdpBroadcast(hp) => {
                let peer = resolve(url, hp)?;
                let socket = UdpSocket::bind(any(&peer)).map_err(open)?;
                socket.set_broadcast(true).map_err(open)?;
                udp(socket, Some(peer))?
            }
            EndpointUrl::TcpIn(hp) => {
                let listener = TcpListener::bind(resolve(url, hp)?).map_err(open)?;
                listener.set_nonblocking(true).map_err(open)?;
                Kind::TcpListen { listener }
            }
            EndpointUrl::TcpOut(hp) => {
                let stream = TcpStream::connect_timeout(&resolve(url, hp)?, TCP_CONNECT_TIMEOUT).map_err(open)?;
                stream_conn(url, stream, poll)?
            }
            EndpointUrl::Serial { port, baud } => {
                let cfg = mavlink::SerialConfig::new(port.clone(), *baud).timeout(poll);
                let mut conn = cfg.connect::<MavMessage>().map_err(open)?;
                conn.set_protocol_version(MavlinkVersion::V2);
                conn.set_allow_recv_any_version(true);
                Kind::Stream { conn: Box::new(conn), serial: true }
            }
        };
        Ok(Self {
            url: url.to_string(),
            kind,
            poll,
            sequence: 0,
            buf: vec![0; 65_536],
            out: Vec::with_capacity(300),
            queue: VecDeque::with_capacity(64),
            stats: EndpointStats::default(),
        })
    }

    /// The URL it was opened with.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The local socket address (UDP and listening TCP endpoints).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.kind {
            Kind::Udp { socket, .. } => socket.local_addr().ok(),
            Kind::TcpListen { listener } => listener.local_addr().ok(),
            Kind::Stream { .. } => None,
        }
    }

    /// Counters.
    pub fn stats(&self) -> EndpointStats {
        self.stats
    }

    /// Number of UDP peers currently served (1 for `udpout`), or 1 for a connected stream.
    pub fn peers(&self) -> usize {
        match &self.kind {
            Kind::Udp { fixed, peers, .. } => peers.len() + usize::from(fixed.is_some()),
            Kind::TcpListen { .. } => 0,
            Kind::Stream { .. } => 1,
        }
    }

    /// True for the endpoints that a silence may have broken without an error: a TCP connection
    /// (a peer gone without closing it) and a serial port (a device that went away). A UDP socket
    /// does not go stale, and must not be re-opened: a new socket has a new local port, and an
    /// ArduPilot `udpin` port answers only the first peer it heard. A `tcpin` listener just
    /// waits.
    pub fn reopens_after_silence(&self) -> bool {
        matches!(&self.kind, Kind::Stream { .. })
    }

    fn broken(&self, reason: impl std::fmt::Display) -> TransportError {
        TransportError::Broken { url: self.url.clone(), reason: reason.to_string() }
    }

    /// The next message, waiting at most the poll timeout; `Ok(None)` when nothing (decodable)
    /// arrived. An error means the endpoint is unusable and must be reopened.
    pub fn recv(&mut self) -> Result<Option<Received>, TransportError> {
        if let Some(r) = self.queue.pop_front() {
            return Ok(Some(r));
        }
        match &mut self.kind {
            Kind::Udp { .. } => self.recv_udp(),
            Kind::TcpListen { listener } => match listener.accept() {
                Ok((stream, from)) => {
                    tracing::info!(url = %self.url, %from, "MAVLink TCP client connected");
                    self.kind = stream_conn(&self.url, stream, self.poll)?;
                    Ok(None)
                }
                Err(e) if is_timeout(&e) => {
                    sleep_until_ns(now_ns() + self.poll.as_nanos() as u64);
                    Ok(None)
                }
                Err(e) => Err(self.broken(e)),
            },
            Kind::Stream { conn, serial } => {
                let r = if *serial { conn.try_recv() } else { conn.recv() };
                match r {
                    Ok((header, message)) => {
                        self.stats.received += 1;
                        Ok(Some(Received { header, message }))
                    }
                    Err(MessageReadError::Io(e)) if is_timeout(&e) => Ok(None),
                    Err(MessageReadError::Io(e)) if e.kind() == ErrorKind::UnexpectedEof => {
                        Err(self.broken("closed by the peer"))
                    }
                    Err(MessageReadError::Io(e)) => Err(self.broken(e)),
                    Err(MessageReadError::Parse(e)) => {
                        self.stats.undecodable += 1;
                        tracing::trace!(url = %self.url, "undecodable MAVLink frame: {e}");
                        Ok(None)
                    }
                }
            }
        }
    }

    fn recv_udp(&mut self) -> Result<Option<Received>, TransportError> {
        let Kind::Udp { socket, fixed, peers } = &mut self.kind else { return Ok(None) };
        let (n, from) = match socket.recv_from(&mut self.buf) {
            Ok(r) => r,
            Err(e) if is_timeout(&e) => return Ok(None),
            // ICMP errors surfacing on the socket (peer not up yet) are not fatal for UDP.
            Err(e) if matches!(e.kind(), ErrorKind::ConnectionRefused | ErrorKind::ConnectionReset) => {
                return Ok(None);
            }
            Err(e) => {
                let reason = e.to_string();
                return Err(TransportError::Broken { url: self.url.clone(), reason });
            }
        };
        let mut reader = mavlink::MavlinkReader::with_capacity(n, &self.buf[..n]);
        let mut any = false;
        // Each iteration consumes at least one byte; bound it anyway.
        for _ in 0..n.max(1) {
            match reader.read_any_message::<MavMessage>() {
                Ok((header, message)) => {
                    any = true;
                    self.stats.received += 1;
                    if self.queue.len() < self.queue.capacity() {
                        self.queue.push_back(Received { header, message });
                    }
                }
                Err(MessageReadError::Io(_)) => break,
                Err(MessageReadError::Parse(e)) => {
                    self.stats.undecodable += 1;
                    tracing::trace!(url = %self.url, "undecodable MAVLink frame: {e}");
                }
            }
        }
        if any && fixed.is_none() {
            let now = now_ns();
            if let Some(p) = peers.iter_mut().find(|p| p.addr == from) {
                p.last_seen_ns = now;
            } else {
                if peers.len() >= MAX_PEERS
                    && let Some(oldest) = peers.iter().enumerate().min_by_key(|(_, p)| p.last_seen_ns).map(|(i, _)| i)
                {
                    peers.swap_remove(oldest);
                }
                tracing::debug!(url = %self.url, %from, "new MAVLink UDP peer");
                peers.push(Peer { addr: from, last_seen_ns: now });
            }
        }
        Ok(self.queue.pop_front())
    }

    /// Sends `message` as MAVLink 2 from `system_id`/`component_id` (the sequence number is the
    /// endpoint's). UDP send errors and a missing peer are not errors: the message is dropped.
    pub fn send(&mut self, system_id: u8, component_id: u8, message: &MavMessage) -> Result<(), TransportError> {
        let header = MavHeader { system_id: u32::from(system_id), component_id, sequence: self.sequence };
        self.sequence = self.sequence.wrapping_add(1);
        match &mut self.kind {
            Kind::Udp { socket, fixed, peers } => {
                self.out.clear();
                if let Err(e) = mavlink::write_versioned_msg(&mut self.out, MavlinkVersion::V2, header, message) {
                    tracing::debug!(url = %self.url, "cannot encode MAVLink message: {e}");
                    return Ok(());
                }
                let now = now_ns();
                peers.retain(|p| now.saturating_sub(p.last_seen_ns) < PEER_TIMEOUT_NS);
                for addr in fixed.iter().chain(peers.iter().map(|p| &p.addr)) {
                    if let Err(e) = socket.send_to(&self.out, addr) {
                        tracing::trace!(url = %self.url, %addr, "UDP send failed: {e}");
                    }
                }
                self.stats.sent += 1;
                Ok(())
            }
            Kind::TcpListen { .. } => Ok(()),
            Kind::Stream { conn, .. } => match conn.send(&header, message) {
                Ok(_) => {
                    self.stats.sent += 1;
                    Ok(())
                }
                Err(e) => Err(TransportError::Broken { url: self.url.clone(), reason: e.to_string() }),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega as apm;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: apm::MavType::MAV_TYPE_GROUND_ROVER,
            autopilot: apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: apm::MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn recv_within(ep: &mut Endpoint, ms: u64) -> Option<Received> {
        let deadline = now_ns() + ms * 1_000_000;
        while now_ns() < deadline {
            if let Some(r) = ep.recv().unwrap() {
                return Some(r);
            }
        }
        None
    }

    #[test]
    fn parses_urls() {
        assert_eq!(EndpointUrl::parse("udpin:0.0.0.0:14550").unwrap(), EndpointUrl::UdpIn("0.0.0.0:14550".into()));
        assert_eq!(
            EndpointUrl::parse("serial:/dev/ttyACM0:57600").unwrap(),
            EndpointUrl::Serial { port: "/dev/ttyACM0".into(), baud: 57600 }
        );
        for bad in ["udpin", "udp:1.2.3.4:5", "udpout::5", "tcpout:host:99999", "serial:/dev/x:0", "serial::9600"] {
            assert!(EndpointUrl::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn udpin_serves_every_peer() {
        let poll = Duration::from_millis(5);
        let mut server = Endpoint::open("udpin:127.0.0.1:0", poll).unwrap();
        let port = server.local_addr().unwrap().port();
        let url = format!("udpout:127.0.0.1:{port}");
        let mut a = Endpoint::open(&url, poll).unwrap();
        let mut b = Endpoint::open(&url, poll).unwrap();
        // UDP sockets keep their ports through a silence.
        assert!(!server.reopens_after_silence() && !a.reopens_after_silence());
        // Before any peer talked, sending is a no-op.
        server.send(1, 1, &heartbeat()).unwrap();
        a.send(7, 191, &heartbeat()).unwrap();
        b.send(8, 191, &heartbeat()).unwrap();
        let mut senders = Vec::new();
        for _ in 0..2 {
            let r = recv_within(&mut server, 500).expect("a message from each client");
            senders.push(r.header.system_id);
        }
        senders.sort_unstable();
        assert_eq!(senders, vec![7, 8]);
        assert_eq!(server.peers(), 2);
        server.send(1, 1, &heartbeat()).unwrap();
        for c in [&mut a, &mut b] {
            let r = recv_within(c, 500).expect("both clients get the reply");
            assert_eq!((r.header.system_id, r.header.component_id), (1, 1));
            assert!(matches!(r.message, MavMessage::HEARTBEAT(h) if h.custom_mode == 4));
        }
    }

    #[test]
    fn garbage_and_unknown_frames_are_skipped() {
        let poll = Duration::from_millis(5);
        let mut server = Endpoint::open("udpin:127.0.0.1:0", poll).unwrap();
        let addr = server.local_addr().unwrap();
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        raw.send_to(&[0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3], addr).unwrap();
        raw.send_to(&[0u8; 40], addr).unwrap();
        // A valid frame after the garbage still arrives.
        let mut good = Vec::new();
        let header = MavHeader { system_id: 3, component_id: 1, sequence: 0 };
        mavlink::write_versioned_msg(&mut good, MavlinkVersion::V2, header, &heartbeat()).unwrap();
        raw.send_to(&good, addr).unwrap();
        let r = recv_within(&mut server, 500).expect("the valid heartbeat");
        assert_eq!(r.header.system_id, 3);
    }

    #[test]
    fn tcp_in_and_out() {
        let poll = Duration::from_millis(5);
        let mut server = Endpoint::open("tcpin:127.0.0.1:0", poll).unwrap();
        let port = server.local_addr().unwrap().port();
        let mut client = Endpoint::open(&format!("tcpout:127.0.0.1:{port}"), poll).unwrap();
        // A connection may be dead without an error after a silence; a listener just waits.
        assert!(client.reopens_after_silence() && !server.reopens_after_silence());
        client.send(9, 191, &heartbeat()).unwrap();
        let r = recv_within(&mut server, 1000).expect("accepted and received");
        assert_eq!(r.header.system_id, 9);
        server.send(1, 1, &heartbeat()).unwrap();
        assert_eq!(recv_within(&mut client, 1000).expect("reply").header.system_id, 1);
        drop(server);
        let deadline = now_ns() + 1_000_000_000;
        let mut failed = false;
        while now_ns() < deadline {
            if client.recv().is_err() {
                failed = true;
                break;
            }
        }
        assert!(failed, "a closed TCP peer is reported");
        assert!(Endpoint::open(&format!("tcpout:127.0.0.1:{port}"), poll).is_err());
    }
}
