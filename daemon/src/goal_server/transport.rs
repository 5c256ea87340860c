//! The goal server's UDP endpoint: many clients at once (every peer that talks to it gets the
//! replies and the telemetry), MAVLink 1 and 2 in, MAVLink 2 out, optional MAVLink 2 signing.
//! The mavlink crate's own `udpin` connection answers only the last sender, hence this module.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig, SigningData};
use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

/// A client is dropped from the broadcast list after this long without a message.
const CLIENT_TIMEOUT: Duration = Duration::from_secs(15);
/// Most clients served at once; beyond that the longest-silent untrusted one is replaced.
const MAX_CLIENTS: usize = 32;
/// Most untrusted clients from one IP address: a flood of new source ports from one host
/// cannot fill the table.
const MAX_UNTRUSTED_PER_HOST: usize = 4;

/// Why the endpoint could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The URL is not one the goal server serves.
    #[error("goal server URL `{0}`: only udpin:HOST:PORT and udpout:HOST:PORT are served")]
    Unsupported(String),
    /// The address does not resolve.
    #[error("goal server URL `{url}`: {reason}")]
    Address {
        /// The URL.
        url: String,
        /// Why.
        reason: String,
    },
    /// The socket could not be opened.
    #[error("goal server socket {addr}: {source}")]
    Socket {
        /// Address.
        addr: String,
        /// OS error.
        source: std::io::Error,
    },
}

/// Counters of what arrived.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TransportStats {
    /// Messages parsed and handed on.
    pub accepted: u64,
    /// Unsigned (or MAVLink 1) messages rejected because signing is required.
    pub rejected_unsigned: u64,
    /// Signed messages whose signature or timestamp did not verify.
    pub rejected_bad_signature: u64,
    /// Frames with a valid CRC that did not decode (unknown enum value and the like).
    pub undecodable: u64,
}

#[derive(Debug, Clone, Copy)]
struct Client {
    addr: SocketAddr,
    last_seen: Instant,
    /// Sent a command meant for us, or signed messages: never evicted by a newcomer.
    trusted: bool,
}

/// A received message with its sender.
#[derive(Debug, Clone)]
pub struct Incoming {
    /// Who sent it.
    pub from: SocketAddr,
    /// Its header.
    pub header: MavHeader,
    /// The message.
    pub message: MavMessage,
    /// Version it arrived in.
    pub version: MavlinkVersion,
}

/// The endpoint.
pub struct Transport {
    socket: UdpSocket,
    fixed_peer: Option<SocketAddr>,
    clients: Vec<Client>,
    signing: Option<SigningData>,
    /// The next sequence number of each of our (system, component) pairs (index system x 256 +
    /// component): a receiver counts gaps per
    /// (system, component), so one shared counter would look like heavy loss.
    sequences: Vec<u8>,
    buf: Vec<u8>,
    out: Vec<u8>,
    /// What arrived so far.
    pub stats: TransportStats,
}

impl std::fmt::Debug for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Transport")
            .field("local", &self.socket.local_addr().ok())
            .field("clients", &self.clients.len())
            .finish()
    }
}

fn resolve(url: &str, hostport: &str) -> Result<SocketAddr, TransportError> {
    hostport
        .to_socket_addrs()
        .map_err(|e| TransportError::Address { url: url.to_string(), reason: e.to_string() })?
        .next()
        .ok_or_else(|| TransportError::Address { url: url.to_string(), reason: "no address".into() })
}

impl Transport {
    /// Opens `url` (`udpin:` binds and serves whoever talks to it; `udpout:` sends to one
    /// peer and also answers it). With `key`, incoming messages must be signed with it and
    /// outgoing ones are signed.
    pub fn open(url: &str, key: Option<[u8; 32]>) -> Result<Self, TransportError> {
        let (scheme, rest) = url.split_once(':').ok_or_else(|| TransportError::Unsupported(url.to_string()))?;
        let (socket, fixed_peer) = match scheme {
            "udpin" => {
                let addr = resolve(url, rest)?;
                (
                    UdpSocket::bind(addr)
                        .map_err(|source| TransportError::Socket { addr: addr.to_string(), source })?,
                    None,
                )
            }
            "udpout" => {
                let peer = resolve(url, rest)?;
                let any: SocketAddr = if peer.is_ipv4() {
                    "0.0.0.0:0".parse().expect("literal")
                } else {
                    "[::]:0".parse().expect("literal")
                };
                (
                    UdpSocket::bind(any).map_err(|source| TransportError::Socket { addr: any.to_string(), source })?,
                    Some(peer),
                )
            }
            _ => return Err(TransportError::Unsupported(url.to_string())),
        };
        socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .map_err(|source| TransportError::Socket { addr: url.to_string(), source })?;
        let signing = key.map(|k| SigningData::from_config(SigningConfig::new(k, 0, true, false)));
        let mut clients = Vec::with_capacity(MAX_CLIENTS);
        if let Some(p) = fixed_peer {
            clients.push(Client { addr: p, last_seen: Instant::now(), trusted: true });
        }
        Ok(Self {
            socket,
            fixed_peer,
            clients,
            signing,
            sequences: vec![0; 256 * 256],
            buf: vec![0; 65536],
            out: Vec::with_capacity(300),
            stats: TransportStats::default(),
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }

    /// True when `addr` is in the broadcast table.
    pub fn is_client(&self, addr: SocketAddr) -> bool {
        self.clients.iter().any(|c| c.addr == addr)
    }

    /// Number of clients currently served.
    pub fn clients(&self) -> usize {
        self.clients.len()
    }

    /// Marks `addr` as a client that sent a command meant for us: a flood of newcomers never
    /// evicts it (it still times out when it goes quiet).
    pub fn trust(&mut self, addr: SocketAddr) {
        if let Some(c) = self.clients.iter_mut().find(|c| c.addr == addr) {
            c.trusted = true;
        }
    }

    /// Records a message from `addr`. A new client takes a free place, else the place of the
    /// longest-silent untrusted client; an IP address has at most
    /// [`MAX_UNTRUSTED_PER_HOST`] untrusted places (signed clients are trusted from the start).
    fn touch(&mut self, addr: SocketAddr) {
        let now = Instant::now();
        if let Some(c) = self.clients.iter_mut().find(|c| c.addr == addr) {
            c.last_seen = now;
            return;
        }
        let trusted = self.signing.is_some();
        if !trusted {
            let same_host = |c: &&Client| !c.trusted && c.addr.ip() == addr.ip();
            let from_host: Vec<usize> = (0..self.clients.len()).filter(|&i| same_host(&&self.clients[i])).collect();
            if from_host.len() >= MAX_UNTRUSTED_PER_HOST {
                // The host's longest-silent untrusted place goes to the newcomer.
                if let Some(&i) = from_host.iter().min_by_key(|&&i| self.clients[i].last_seen) {
                    self.clients[i] = Client { addr, last_seen: now, trusted };
                }
                return;
            }
        }
        if self.clients.len() >= MAX_CLIENTS {
            let victim = self
                .clients
                .iter()
                .enumerate()
                .filter(|(_, c)| !c.trusted)
                .min_by_key(|(_, c)| c.last_seen)
                .map(|(i, _)| i);
            match victim {
                Some(i) => {
                    self.clients.swap_remove(i);
                }
                // Every place is trusted: the newcomer is answered, not broadcast to.
                None => return,
            }
        }
        self.clients.push(Client { addr, last_seen: now, trusted });
    }

    /// Waits up to the read timeout for one datagram and returns the messages in it.
    pub fn receive(&mut self, out: &mut Vec<Incoming>) {
        let (n, from) = match self.socket.recv_from(&mut self.buf) {
            Ok(r) => r,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {
                return;
            }
            Err(e) => {
                tracing::debug!("goal server receive: {e}");
                return;
            }
        };
        let mut reader = mavlink::MavlinkReader::with_capacity(n, &self.buf[..n]);
        let mut got_any = false;
        // Each iteration consumes at least one byte; bound it anyway.
        for _ in 0..n.max(1) {
            let raw = match reader.read_any_raw_message::<MavMessage>() {
                Ok(raw) => raw,
                Err(MessageReadError::Io(_)) => break,
                Err(MessageReadError::Parse(_)) => {
                    self.stats.undecodable += 1;
                    continue;
                }
            };
            if let Some(sd) = &self.signing {
                match &raw {
                    MAVLinkMessageRaw::V1(_) => {
                        self.stats.rejected_unsigned += 1;
                        continue;
                    }
                    MAVLinkMessageRaw::V2(r) => {
                        let signed = r.incompatibility_flags() & mavlink::consts::v2::IFLAG_SIGNED != 0;
                        if !sd.verify_signature(r) {
                            if signed {
                                self.stats.rejected_bad_signature += 1;
                            } else {
                                self.stats.rejected_unsigned += 1;
                            }
                            continue;
                        }
                    }
                }
            }
            match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
                Ok(message) => {
                    self.stats.accepted += 1;
                    got_any = true;
                    let header = MavHeader {
                        system_id: raw.system_id(),
                        component_id: raw.component_id(),
                        sequence: raw.sequence(),
                    };
                    out.push(Incoming { from, header, message, version: raw.version() });
                }
                Err(_) => self.stats.undecodable += 1,
            }
        }
        if got_any {
            self.touch(from);
        }
    }

    fn encode(&mut self, system_id: u8, component_id: u8, msg: &MavMessage) -> bool {
        self.out.clear();
        let seq = &mut self.sequences[usize::from(system_id) * 256 + usize::from(component_id)];
        let header = MavHeader { system_id: u32::from(system_id), component_id, sequence: *seq };
        *seq = seq.wrapping_add(1);
        mavlink::write_versioned_msg_signed(&mut self.out, MavlinkVersion::V2, header, msg, self.signing.as_ref())
            .is_ok()
    }

    /// Sends `msg` to one client.
    pub fn send_to(&mut self, to: SocketAddr, system_id: u8, component_id: u8, msg: &MavMessage) {
        if self.encode(system_id, component_id, msg) {
            let _ = self.socket.send_to(&self.out, to);
        }
    }

    /// Sends `msg` to every client heard from recently (and the fixed peer of `udpout`).
    pub fn broadcast(&mut self, system_id: u8, component_id: u8, msg: &MavMessage) {
        let now = Instant::now();
        let fixed = self.fixed_peer;
        self.clients.retain(|c| Some(c.addr) == fixed || now.duration_since(c.last_seen) < CLIENT_TIMEOUT);
        if self.clients.is_empty() || !self.encode(system_id, component_id, msg) {
            return;
        }
        for c in &self.clients {
            let _ = self.socket.send_to(&self.out, c.addr);
        }
    }
}

/// Reads a signing key file: 32 raw bytes, or 64 hexadecimal digits (whitespace ignored).
pub fn read_key(path: &std::path::Path) -> Result<[u8; 32], String> {
    let bytes = std::fs::read(path).map_err(|e| format!("signing key {}: {e}", path.display()))?;
    if bytes.len() == 32 {
        let mut k = [0u8; 32];
        k.copy_from_slice(&bytes);
        return Ok(k);
    }
    let hex: String = String::from_utf8_lossy(&bytes).chars().filter(|c| !c.is_whitespace()).collect();
    if hex.len() != 64 || !hex.chars().all(|c| c.is_ascii_hexdigit()) {
        return Err(format!("signing key {}: expected 32 bytes or 64 hex digits", path.display()));
    }
    let mut k = [0u8; 32];
    for (i, b) in k.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
            .map_err(|e| format!("signing key {}: {e}", path.display()))?;
    }
    Ok(k)
}
