//! Writing a run's files: `metrics.json`, `trace.csv`, `plot.svg`, `run.mcap`.

use super::RunResult;
use anyhow::{Context, Result};
use formation_config::Config;
use std::io::Write;
use std::path::Path;

/// `metrics.json` text (pretty, stable key order, newline-terminated).
pub fn metrics_json(result: &RunResult) -> String {
    let mut s = serde_json::to_string_pretty(&result.metrics).expect("metrics serialize");
    s.push('\n');
    s
}

/// Writes `trace.csv`: one row per robot per recorded tick.
pub fn write_trace(result: &RunResult, cfg: &Config, w: &mut impl Write) -> std::io::Result<()> {
    writeln!(w, "time_s,robot,x_m,y_m,theta_rad,v_mps,w_radps,mode,formation_error_m")?;
    for r in &result.trace {
        writeln!(
            w,
            "{:.4},{},{:.6},{:.6},{:.6},{:.6},{:.6},{},{:.6}",
            r.time,
            cfg.robots[r.robot].id,
            r.x,
            r.y,
            r.theta,
            r.v,
            r.omega,
            r.mode.name(),
            r.formation_error
        )?;
    }
    Ok(())
}

/// Writes all four files into `dir` (created if missing).
pub fn write_all(result: &RunResult, cfg: &Config, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating output directory {}", dir.display()))?;
    let m = dir.join("metrics.json");
    std::fs::write(&m, metrics_json(result)).with_context(|| format!("writing {}", m.display()))?;
    let t = dir.join("trace.csv");
    let mut f =
        std::io::BufWriter::new(std::fs::File::create(&t).with_context(|| format!("creating {}", t.display()))?);
    write_trace(result, cfg, &mut f).with_context(|| format!("writing {}", t.display()))?;
    f.flush()?;
    let p = dir.join("plot.svg");
    super::plot::write_svg(result, cfg, &p)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("writing {}", p.display()))?;
    let r = dir.join("run.mcap");
    crate::record::simulation::write(result, cfg, &r).with_context(|| format!("writing {}", r.display()))?;
    Ok(())
}
