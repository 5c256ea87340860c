//! Recording the ticks of a command that runs in real time (`run`, `simulate --realtime`):
//! the MCAP file and the live view, fed through one ring by one writer thread.

use super::foxglove::LiveServer;
use super::live::SCENE_LATCH;
use super::{Channel, Channels, McapRecorder, RecordError, live, simulation};
use anyhow::{Context, Result};
use formation_config::Config;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// The writer thread of a recording.
pub type Writer = std::thread::JoinHandle<Result<live::RecordSummary, RecordError>>;

/// Starts what records the ticks, if anything does: the MCAP file at `file` (with the scene:
/// the map, the bodies, the planned paths) and the live view on `live`, fed by one writer
/// thread; returns the loop's end of the ring and the thread.
pub fn start(
    cfg: &Config,
    goals: &[Vec<formation_control::vec2::Vec2>],
    file: Option<&Path>,
    live: Option<std::net::SocketAddr>,
    epoch_ns: u64,
) -> Result<Option<(live::RecordTap, Writer, live::NoteSender)>> {
    if file.is_none() && live.is_none() {
        return Ok(None);
    }
    let ids: Vec<String> = cfg.robots.iter().map(|r| r.id.clone()).collect();
    let scene = simulation::scene_of(cfg, goals, 0.0);
    let file = file
        .map(|path| {
            let create = || -> Result<McapRecorder, RecordError> {
                let mut rec = McapRecorder::create(path, &ids)?;
                rec.scene(0.0, &scene.message())?;
                Ok(rec)
            };
            let rec = create().with_context(|| format!("creating the recording {}", path.display()))?;
            tracing::info!(file = %path.display(), "recording every tick");
            anyhow::Ok(rec)
        })
        .transpose()?;
    let live = live
        .map(|addr| {
            let server = LiveServer::bind(addr, &Channels::new(&ids)).context("starting the live view")?;
            let addr = server.local_addr().unwrap_or(addr);
            if !addr.ip().is_loopback() {
                tracing::warn!(%addr, "the live view listens beyond this computer: anyone on that network can watch the fleet");
            }
            let (feed, _thread) = server.spawn(Arc::new(AtomicBool::new(false))).context("starting the live view")?;
            feed.latch(Channel::Scene, SCENE_LATCH, 0, scene.message().to_string().as_bytes());
            tracing::info!(url = %format!("ws://{addr}"), "live view (Foxglove WebSocket) listening");
            anyhow::Ok(feed)
        })
        .transpose()?;
    let (tap, sink) = live::channel(cfg);
    let notes = sink.notes(epoch_ns);
    let outputs = live::Outputs::new(file, live, scene);
    let writer = live::spawn_writer(sink, outputs, ids).context("spawning the recording's writer thread")?;
    Ok(Some((tap, writer, notes)))
}

/// Waits for the writer to drain the ring, finish the file (`file`) and close the live view;
/// the summary's line about it and what it wrote.
pub fn finish(writer: Writer, file: Option<&Path>) -> (String, Option<live::RecordSummary>) {
    let what = file.map_or_else(|| "the live view".to_string(), |p| format!("recording {}", p.display()));
    match writer.join() {
        Ok(Ok(s)) => {
            if s.lost > 0 {
                tracing::warn!(lost = s.lost, "the recording's writer fell behind: records lost");
            }
            let messages = if file.is_some() { format!(" ({} messages)", s.messages) } else { String::new() };
            let mut line = format!("\n  {what}: {} robot records{messages}, {} lost", s.records, s.lost);
            if s.live_dropped > 0 {
                line.push_str(&format!("; the live view dropped {} messages", s.live_dropped));
            }
            (line, Some(s))
        }
        Ok(Err(e)) => {
            tracing::error!("{what} failed: {e}");
            (format!("\n  {what} FAILED: {e}"), None)
        }
        Err(_) => {
            tracing::error!("{what}: the writer thread panicked");
            (format!("\n  {what} FAILED: its writer thread panicked"), None)
        }
    }
}
