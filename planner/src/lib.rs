//! # formation-planner
//!
//! The seed paper's section 3: a Voronoi decomposition of the map, A* for the minimum-cost path
//! from start to goal, and the sub-goals along it that the leader drives through.
//!
//! * [`Roadmap::build`] (once per map and clearance) samples every obstacle boundary and the
//!   bounds' sides, triangulates the samples (delaunator's Delaunay) and keeps the dual Voronoi
//!   edges, except those between two consecutive samples of one boundary (which only cut across
//!   that boundary piece): what is left traces the generalized Voronoi diagram, the points
//!   equidistant from the two nearest boundaries, which keeps the largest clearance. Every
//!   edge's clearance is then computed exactly against the obstacles and the bounds (a grid
//!   index keeps that local), and only edges admitting [`RoadmapConfig::clearance`] are kept;
//!   edges the sampling put just below it are moved onto the exact medial axis and split until
//!   they clear (complete for passages 1 mm wider than twice the clearance).
//! * [`Roadmap::plan`] (one query, also for replanning from the leader's pose) takes the straight
//!   segment when it keeps the clearance; otherwise it links start and goal to nearby roadmap
//!   nodes with clear segments, runs A* (integer costs in µm, optionally weighted by low
//!   clearance) and shortcuts the path by line of sight at the same clearance; the turning points
//!   left are the [`Plan::subgoals`].
//!
//! Why sampled boundaries and not an exact segment Voronoi diagram (boostvoronoi) or a grid:
//! a Delaunay triangulation of points is fast and robust, circles need no special case, and the
//! sampling error only moves the edges (by at most `h^2 / (8 w)` in a passage of width `w` for a
//! spacing `h`), never the safety, since each kept edge's clearance is computed exactly from the
//! true boundaries; a brushfire grid would tie both the accuracy and the cost to a resolution.
//!
//! ```
//! use formation_config::map::{Bounds, Map, Obstacle};
//! use formation_control::vec2::Vec2;
//! use formation_planner::{PlanError, Roadmap, RoadmapConfig};
//!
//! // A 30 m x 20 m site split by a wall with a 4 m gap in the middle (y from 8 to 12).
//! let rect = |x0: f64, y0: f64, x1: f64, y1: f64| Obstacle::Polygon {
//!     vertices: vec![Vec2::new(x0, y0), Vec2::new(x1, y0), Vec2::new(x1, y1), Vec2::new(x0, y1)],
//! };
//! let map = Map {
//!     bounds: Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(30.0, 20.0) },
//!     obstacles: vec![rect(14.0, 0.0, 16.0, 8.0), rect(14.0, 12.0, 16.0, 20.0)],
//! };
//! let cfg = RoadmapConfig { clearance: 1.0, ..RoadmapConfig::default() };
//! let roadmap = Roadmap::build(&map, &cfg)?;
//!
//! let (start, goal) = (Vec2::new(5.0, 17.0), Vec2::new(25.0, 17.0));
//! let plan = roadmap.plan(start, goal)?;
//! assert_eq!(*plan.subgoals.last().unwrap(), goal);
//! assert!(plan.subgoals.len() >= 2); // through the gap
//! assert!(plan.min_clearance_m >= 1.0);
//!
//! // A 2.2 m clearance does not fit through the 4 m gap.
//! let wide = Roadmap::build(&map, &RoadmapConfig { clearance: 2.2, ..cfg })?;
//! assert!(matches!(wide.plan(start, goal), Err(PlanError::NoPath { .. })));
//! // Bad input is an error, not a panic.
//! assert!(matches!(roadmap.plan(Vec2::new(f64::NAN, 1.0), goal), Err(PlanError::InvalidInput { .. })));
//! # Ok::<(), PlanError>(())
//! ```

mod anyangle;
mod config;
mod corners;
mod error;
mod geom;
mod grid;
mod index;
mod plan;
mod retract;
mod roadmap;
mod sampling;
mod search;
mod shortcut;
mod visibility;
mod voronoi;

pub use config::RoadmapConfig;
pub use error::{Endpoint, PlanError};
pub use plan::Plan;
pub use roadmap::{MAX_SITES, Roadmap, RoadmapStats};
