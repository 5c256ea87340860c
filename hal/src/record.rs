//! Recording what the HAL sent each robot and what the robot reported back: the set-point /
//! response log that `formationd identify` fits a vehicle model to.
//!
//! The log is CSV, one row per set-point or response, on the HAL's monotonic clock:
//!
//! ```text
//! time_s,robot,kind,v_mps,w_radps
//! 12.340000,leader,setpoint,0.400000,0.000000
//! 12.352113,leader,response,0.391250,0.002100
//! ```
//!
//! A set-point is the (v, omega) the HAL wrote (a stop is a set-point of zero); a response is
//! the measured (v, omega) of a state that arrived. [`Recorded`] wraps any [`Backend`] and hands
//! rows to a writer thread through a bounded channel: a full channel drops rows (counted and
//! reported when the recording ends), it never blocks the bridge.

use crate::backend::{Backend, BackendError, BackendState, Health, WheelCommand};
use formation_control::kinematics::Twist;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

/// Rows the channel to the writer holds before it drops.
const CHANNEL_ROWS: usize = 65_536;

/// What a row records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowKind {
    /// The HAL sent this (v, omega).
    Setpoint,
    /// The robot reported this (v, omega).
    Response,
}

impl RowKind {
    /// The `kind` column.
    pub fn as_str(self) -> &'static str {
        match self {
            RowKind::Setpoint => "setpoint",
            RowKind::Response => "response",
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Row {
    t_ns: u64,
    robot: usize,
    kind: RowKind,
    twist: Twist,
}

/// Why a recording could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("recording to {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// A set-point / response log being written; [`ResponseRecorder::handle`] gives the backends
/// their end of it.
#[derive(Debug)]
pub struct ResponseRecorder {
    tx: Option<SyncSender<Row>>,
    dropped: Arc<AtomicU64>,
    writer: Option<JoinHandle<Result<u64, std::io::Error>>>,
    path: PathBuf,
}

/// How a recording ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordSummary {
    /// Rows written.
    pub rows: u64,
    /// Rows dropped because the writer could not keep up.
    pub dropped: u64,
}

impl ResponseRecorder {
    /// Creates `path` (replacing it, or appending to it when `append` and it exists) and starts
    /// its writer; `names[i]` is robot `i`'s id (the fleet's configuration order).
    pub fn create(path: &Path, names: Vec<String>, append: bool) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io { path: path.to_path_buf(), source };
        let continued = append && std::fs::metadata(path).is_ok_and(|m| m.len() > 0);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(continued)
            .truncate(!continued)
            .open(path)
            .map_err(io)?;
        let mut out = BufWriter::new(file);
        if !continued {
            writeln!(out, "time_s,robot,kind,v_mps,w_radps").map_err(io)?;
        }
        let (tx, rx) = sync_channel(CHANNEL_ROWS);
        let writer = std::thread::Builder::new()
            .name("response-log".into())
            .spawn(move || write_rows(rx, out, &names))
            .map_err(io)?;
        Ok(Self { tx: Some(tx), dropped: Arc::new(AtomicU64::new(0)), writer: Some(writer), path: path.to_path_buf() })
    }

    /// The end a backend records through.
    pub fn handle(&self) -> Option<RecorderHandle> {
        Some(RecorderHandle { tx: self.tx.clone()?, dropped: Arc::clone(&self.dropped) })
    }

    /// Flushes and closes the log (once every handle is gone: drop the backends first).
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.close()
    }

    fn close(&mut self) -> Result<RecordSummary, RecordError> {
        drop(self.tx.take());
        let rows = match self.writer.take().map(|w| w.join()) {
            Some(Ok(Ok(rows))) => rows,
            Some(Ok(Err(source))) => return Err(RecordError::Io { path: self.path.clone(), source }),
            Some(Err(_)) => {
                let source = std::io::Error::other("the writer thread panicked");
                return Err(RecordError::Io { path: self.path.clone(), source });
            }
            None => 0,
        };
        Ok(RecordSummary { rows, dropped: self.dropped.load(Ordering::Relaxed) })
    }
}

impl Drop for ResponseRecorder {
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = self.close();
        }
    }
}

fn write_rows(rx: Receiver<Row>, mut out: BufWriter<std::fs::File>, names: &[String]) -> Result<u64, std::io::Error> {
    let mut rows = 0;
    for r in rx {
        let name = names.get(r.robot).map_or("?", |n| n.as_str());
        writeln!(out, "{:.6},{name},{},{:.6},{:.6}", r.t_ns as f64 * 1e-9, r.kind.as_str(), r.twist.v, r.twist.omega)?;
        rows += 1;
    }
    out.flush()?;
    Ok(rows)
}

/// A backend's end of a [`ResponseRecorder`].
#[derive(Debug, Clone)]
pub struct RecorderHandle {
    tx: SyncSender<Row>,
    dropped: Arc<AtomicU64>,
}

impl RecorderHandle {
    fn record(&self, t_ns: u64, robot: usize, kind: RowKind, twist: Twist) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
            self.tx.try_send(Row { t_ns, robot, kind, twist })
        {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// A backend whose set-points and responses are recorded (or not: without a handle it only
/// passes through).
#[derive(Debug)]
pub struct Recorded<B> {
    inner: B,
    recorder: Option<RecorderHandle>,
    /// Fleet index of each of the backend's robots.
    fleet_index: Vec<usize>,
    now_ns: u64,
}

impl<B: Backend> Recorded<B> {
    /// `inner`, whose robot `i` is the fleet's robot `fleet_index[i]`, recorded through
    /// `recorder` when given.
    pub fn new(inner: B, fleet_index: Vec<usize>, recorder: Option<RecorderHandle>) -> Self {
        // Until the first poll (a stop before it), set-points carry the time of creation.
        Self { inner, recorder, fleet_index, now_ns: crate::clock::now_ns() }
    }

    /// The wrapped backend.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    fn record(&self, i: usize, t_ns: u64, kind: RowKind, twist: Twist) {
        if let Some(r) = &self.recorder {
            r.record(t_ns, self.fleet_index.get(i).copied().unwrap_or(usize::MAX), kind, twist);
        }
    }
}

impl<B: Backend> Backend for Recorded<B> {
    fn robots(&self) -> usize {
        self.inner.robots()
    }

    fn poll(&mut self, now_ns: u64) -> Result<(), BackendError> {
        self.now_ns = now_ns;
        self.inner.poll(now_ns)
    }

    fn take_state(&mut self, i: usize) -> Option<BackendState> {
        let s = self.inner.take_state(i)?;
        self.record(i, s.stamp_ns, RowKind::Response, s.twist);
        Some(s)
    }

    fn write_command(&mut self, i: usize, command: &WheelCommand) -> Result<(), BackendError> {
        self.inner.write_command(i, command)?;
        // A non-finite command is a stop (as every backend takes it).
        let twist = if command.twist.is_finite() { command.twist } else { Twist::default() };
        self.record(i, self.now_ns, RowKind::Setpoint, twist);
        Ok(())
    }

    fn stop(&mut self, i: usize) -> Result<(), BackendError> {
        self.inner.stop(i)?;
        self.record(i, self.now_ns, RowKind::Setpoint, Twist::default());
        Ok(())
    }

    fn health(&self, i: usize) -> Health {
        self.inner.health(i)
    }
}
