//! `formationd plan`: one roadmap query on a map file, as JSON, with an optional SVG of the map,
//! the Voronoi roadmap and the path.

use crate::simulate::plot::{canvas_size, finish, map_chart};
use anyhow::Result;
use formation_config::map::Map;
use formation_control::vec2::Vec2;
use formation_planner::{Plan, PlanError, Roadmap, RoadmapConfig};
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::process::ExitCode;

/// What `plan` prints.
#[derive(Debug, Serialize)]
pub struct PlanReport {
    /// Sub-goals, the last one the goal, m.
    pub subgoals: Vec<[f64; 2]>,
    /// Length of the path from the start through the sub-goals, m.
    pub length_m: f64,
    /// Smallest clearance along it, m.
    pub min_clearance_m: f64,
    /// Roadmap nodes.
    pub roadmap_nodes: usize,
    /// Roadmap edges.
    pub roadmap_edges: usize,
}

/// Parses `X,Y`.
pub fn parse_point(s: &str) -> Result<Vec2, String> {
    let (x, y) = s.split_once(',').ok_or_else(|| format!("`{s}` is not X,Y"))?;
    let p = |v: &str| v.trim().parse::<f64>().map_err(|_| format!("`{v}` in `{s}` is not a number"));
    Ok(Vec2::new(p(x)?, p(y)?))
}

/// Runs the query; prints JSON, or the error with the planner's exit code.
pub fn run(map_file: &Path, from: Vec2, to: Vec2, clearance: f64, svg: Option<&Path>) -> Result<ExitCode> {
    let cfg = RoadmapConfig { clearance, ..RoadmapConfig::default() };
    let fail = |e: PlanError| {
        eprintln!("formationd: plan: {e}");
        ExitCode::from(e.exit_code())
    };
    let map = match formation_config::load_map_file(map_file) {
        Ok(m) => m,
        Err(e) => return Ok(fail(PlanError::MapFile(e))),
    };
    let roadmap = match Roadmap::build(&map, &cfg) {
        Ok(r) => r,
        Err(e) => return Ok(fail(e)),
    };
    let plan = roadmap.plan(from, to);
    if let Some(p) = svg {
        draw(&map, &roadmap, from, to, plan.as_ref().ok(), p)
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", p.display()))?;
    }
    let plan = match plan {
        Ok(p) => p,
        Err(e) => return Ok(fail(e)),
    };
    let report = PlanReport {
        subgoals: plan.subgoals.iter().map(|g| [g.x, g.y]).collect(),
        length_m: plan.length_m,
        min_clearance_m: plan.min_clearance_m,
        roadmap_nodes: roadmap.node_count(),
        roadmap_edges: roadmap.edge_count(),
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(ExitCode::SUCCESS)
}

fn draw(
    map: &Map,
    roadmap: &Roadmap,
    from: Vec2,
    to: Vec2,
    plan: Option<&Plan>,
    path: &Path,
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let b = map.bounds;
    let root = SVGBackend::new(path, canvas_size(&b)).into_drawing_area();
    root.fill(&WHITE)?;
    let caption = match plan {
        Some(p) => format!("roadmap and path: {:.1} m, min clearance {:.2} m", p.length_m, p.min_clearance_m),
        None => "roadmap (no path)".to_string(),
    };
    let mut chart = map_chart(&root, caption, map)?;
    let edge = RGBColor(120, 170, 230);
    chart
        .draw_series(
            roadmap.edges().map(|(a, c, _)| PathElement::new(vec![(a.x, a.y), (c.x, c.y)], edge.stroke_width(1))),
        )?
        .label("Voronoi roadmap")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], edge.stroke_width(2)));
    if let Some(p) = plan {
        let pts: Vec<(f64, f64)> =
            std::iter::once(from).chain(p.subgoals.iter().copied()).map(|v| (v.x, v.y)).collect();
        chart
            .draw_series(LineSeries::new(pts, RGBColor(30, 80, 220).stroke_width(3)))?
            .label("path")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(30, 80, 220).stroke_width(3)));
        chart
            .draw_series(p.subgoals.iter().map(|g| Cross::new((g.x, g.y), 7, BLACK.stroke_width(2))))?
            .label("sub-goal")
            .legend(|(x, y)| Cross::new((x + 8, y), 5, BLACK.stroke_width(2)));
    }
    chart.draw_series([(from, GREEN), (to, RED)].iter().map(|(p, c)| Circle::new((p.x, p.y), 6, c.filled())))?;
    finish(&mut chart, &root)
}
