//! `plot.svg`: the map, trajectories (leader blue), footprints, sub-goals and mode changes,
//! axes in metres with equal aspect.

use super::RunResult;
use formation_config::map::Obstacle;
use formation_config::{Config, Role};
use formation_control::automaton::Mode;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// Seconds between drawn footprints.
const FOOTPRINT_EVERY_S: f64 = 5.0;

fn robot_color(cfg: &Config, i: usize) -> RGBColor {
    const FOLLOWERS: [RGBColor; 6] = [
        RGBColor(230, 120, 20),
        RGBColor(40, 160, 60),
        RGBColor(200, 40, 120),
        RGBColor(140, 90, 200),
        RGBColor(20, 170, 170),
        RGBColor(120, 120, 40),
    ];
    if cfg.robots[i].role == Role::Leader && cfg.first_leader() == Some(i) {
        RGBColor(30, 80, 220)
    } else {
        FOLLOWERS[i % FOLLOWERS.len()]
    }
}

fn mode_color(m: Mode) -> RGBColor {
    match m {
        Mode::Avoid => RGBColor(220, 30, 30),
        Mode::Slide => RGBColor(250, 180, 0),
        Mode::Navigate => RGBColor(0, 150, 0),
        Mode::Formation => RGBColor(0, 190, 190),
        Mode::Arrived => RGBColor(0, 0, 0),
        Mode::Failsafe => RGBColor(160, 0, 160),
        Mode::Idle => RGBColor(120, 120, 120),
        Mode::Blocked => RGBColor(90, 40, 0),
    }
}

/// Outline of an obstacle as a closed polygon (circles as 48-gons), m.
pub(crate) fn obstacle_outline(o: &Obstacle) -> Vec<(f64, f64)> {
    match o {
        Obstacle::Circle { center, radius } => circle_points(center.x, center.y, *radius),
        Obstacle::Polygon { vertices } => vertices.iter().map(|v| (v.x, v.y)).collect(),
    }
}

/// Canvas size in pixels for bounds `b`, with the plot area at equal aspect.
pub(crate) fn canvas_size(b: &formation_config::map::Bounds) -> (u32, u32) {
    let (xr, yr) = (b.max.x - b.min.x, b.max.y - b.min.y);
    let plot_w = 1100.0;
    let plot_h = (plot_w * yr / xr).clamp(200.0, 2000.0);
    (plot_w as u32 + 60 + 20, plot_h as u32 + 50 + 40)
}

/// The chart both plots draw on: `title`, axes in metres at equal aspect, light mesh, and the
/// map's obstacles (with a legend entry).
pub(crate) type MapChart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Builds the [`MapChart`] of `map` on `root`.
pub(crate) fn map_chart<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    title: String,
    map: &formation_config::map::Map,
) -> Result<MapChart<'a, 'b>, Box<dyn std::error::Error + Send + Sync>> {
    let b = map.bounds;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin_left(5)
        .margin_right(20)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(b.min.x..b.max.x, b.min.y..b.max.y)?;
    chart
        .configure_mesh()
        .x_desc("x east [m]")
        .y_desc("y north [m]")
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let grey = RGBColor(150, 150, 150).mix(0.7).filled();
    for (k, o) in map.obstacles.iter().enumerate() {
        let series = chart.draw_series(std::iter::once(Polygon::new(obstacle_outline(o), grey)))?;
        if k == 0 {
            series.label("obstacle").legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], grey));
        }
    }
    Ok(chart)
}

/// Draws the legend of `chart` and writes the file.
pub(crate) fn finish<'a, 'b>(
    chart: &mut MapChart<'a, 'b>,
    root: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

fn circle_points(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..48)
        .map(|k| {
            let a = k as f64 / 48.0 * std::f64::consts::TAU;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

/// Draws the run into an SVG file.
pub fn write_svg(
    result: &RunResult,
    cfg: &Config,
    path: &Path,
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let b = cfg.map.bounds;
    let (xr, yr) = (b.max.x - b.min.x, b.max.y - b.min.y);
    let plot_w = 1100.0;
    let plot_h = (plot_w * yr / xr).clamp(200.0, 2000.0);
    let (left, bottom, top, right) = (60u32, 50u32, 40u32, 20u32);
    let size = (plot_w as u32 + left + right, plot_h as u32 + bottom + top);
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let title = format!(
        "{} ({} automaton): {}",
        cfg.scenario.name,
        result.metrics.automaton,
        if result.metrics.goal_reached { "goal reached" } else { "goal NOT reached" }
    );
    let mut chart = map_chart(&root, title, &cfg.map)?;
    // Followers first, so the leaders' lines stay on top.
    let mut order: Vec<usize> = (0..cfg.robots.len()).collect();
    order.sort_by_key(|&i| cfg.robots[i].role == Role::Leader);
    for i in order {
        let color = robot_color(cfg, i);
        let pts: Vec<(f64, f64)> = result.trace.iter().filter(|r| r.robot == i).map(|r| (r.x, r.y)).collect();
        let label = format!("{} ({})", cfg.robots[i].id, cfg.robots[i].role.name());
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3)));
        // Footprints with a heading tick.
        let radius = cfg.robots[i].params.robot.radius;
        let mut next = 0.0;
        for r in result.trace.iter().filter(|r| r.robot == i) {
            if r.time + 1e-9 >= next {
                next += FOOTPRINT_EVERY_S;
                chart.draw_series(std::iter::once(Polygon::new(
                    circle_points(r.x, r.y, radius),
                    color.mix(0.25).filled(),
                )))?;
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(r.x, r.y), (r.x + radius * r.theta.cos(), r.y + radius * r.theta.sin())],
                    color.stroke_width(2),
                )))?;
            }
        }
    }
    let subgoals: Vec<(f64, f64)> = result.subgoals.iter().flatten().map(|g| (g.x, g.y)).collect();
    if !subgoals.is_empty() {
        chart
            .draw_series(subgoals.iter().map(|&p| Cross::new(p, 7, BLACK.stroke_width(2))))?
            .label("sub-goal")
            .legend(|(x, y)| Cross::new((x + 8, y), 5, BLACK.stroke_width(2)));
    }
    for mode in Mode::ALL {
        let pts: Vec<(f64, f64)> =
            result.transitions.iter().filter(|t| t.to == mode).map(|t| (t.position.x, t.position.y)).collect();
        if pts.is_empty() {
            continue;
        }
        let c = mode_color(mode);
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))?
            .label(format!("-> {}", mode.name()))
            .legend(move |(x, y)| Circle::new((x + 8, y), 4, c.filled()));
    }
    finish(&mut chart, &root)
}
