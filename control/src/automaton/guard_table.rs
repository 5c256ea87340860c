//! The obstacle part of the guard table, shared by the leader (NAV) and the follower (FORMATION):
//! rows L3 to L7 of spec §7.2, or the naive baseline of §7.4.

use super::guards::{blocked, clear};
use crate::angle::wrap;
use crate::laws::obstacle::ObstacleObs;
use crate::params::{AutomatonKind, ObstacleParams};
use crate::vec2::{Vec2, cross};
use core::f64::consts::FRAC_PI_2;

/// Where a robot is in the avoidance cycle; `Nominal` is NAV or FORMATION.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Phase {
    Nominal,
    Avoid,
    Slide,
}

/// Per-tick quantities of the nearest obstacle seen from P (spec §7.1).
#[derive(Debug, Clone, Copy)]
pub(crate) struct ObstacleView {
    pub obstacle: ObstacleObs,
    pub distance: f64,
    pub normal: Vec2,
    pub sigma_p: f64,
    pub approaching: bool,
}

impl ObstacleView {
    pub fn new(obstacle: ObstacleObs, p: Vec2, theta: f64) -> Self {
        let (normal, alpha) = obstacle.normal(p);
        let sigma_p = wrap(theta - alpha);
        Self { obstacle, distance: obstacle.distance(p), normal, sigma_p, approaching: sigma_p.cos() > 0.0 }
    }
}

/// The latched side, the obstacle it was latched for, and the ticks since the last obstacle
/// transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct AvoidMemory {
    pub side: f64,
    pub obstacle_id: Option<u32>,
    pub dwell: u32,
}

impl Default for AvoidMemory {
    /// No side latched; the last transition long ago (the first one may fire at once).
    fn default() -> Self {
        Self { side: 0.0, obstacle_id: None, dwell: u32::MAX }
    }
}

fn side_on_entry(view: &ObstacleView, u_nom: Vec2) -> f64 {
    if cross(&view.normal, &u_nom) >= 0.0 { 1.0 } else { -1.0 }
}

fn side_on_slide(view: &ObstacleView) -> f64 {
    if view.sigma_p >= 0.0 { 1.0 } else { -1.0 }
}

/// Evaluates the obstacle guards for one tick and returns the next phase; `hold` keeps the
/// sliding automaton's phase this tick (its switch budget is spent).
#[allow(clippy::too_many_arguments)]
pub(crate) fn next_phase(
    phase: Phase,
    memory: &mut AvoidMemory,
    view: Option<&ObstacleView>,
    p: Vec2,
    u_nom: Vec2,
    l_ahead: f64,
    params: &ObstacleParams,
    kind: AutomatonKind,
    hold: bool,
) -> Phase {
    memory.dwell = memory.dwell.saturating_add(1);
    let Some(v) = view else {
        memory.obstacle_id = None;
        return Phase::Nominal;
    };
    // A new nearest obstacle re-latches the side without counting as a transition.
    if phase != Phase::Nominal && memory.obstacle_id != Some(v.obstacle.id) {
        memory.side = if phase == Phase::Slide { side_on_slide(v) } else { side_on_entry(v, u_nom) };
        memory.obstacle_id = Some(v.obstacle.id);
    }
    // Minimum dwell (sliding automaton only): no obstacle transition within `min_dwell_ticks` of
    // the last one, so noise cannot make the modes chatter (the safety filter keeps the robot
    // safe meanwhile); nor while the switch budget is spent (`hold`, see
    // [`super::SwitchBudget`]).
    if kind == AutomatonKind::Sliding && (hold || memory.dwell < params.min_dwell_ticks) {
        return phase;
    }
    let next = guards(phase, memory, v, p, u_nom, l_ahead, params, kind);
    if next != phase {
        memory.dwell = 0;
    }
    next
}

#[allow(clippy::too_many_arguments)]
fn guards(
    phase: Phase,
    memory: &mut AvoidMemory,
    v: &ObstacleView,
    p: Vec2,
    u_nom: Vec2,
    l_ahead: f64,
    params: &ObstacleParams,
    kind: AutomatonKind,
) -> Phase {
    let d = v.distance;
    let is_blocked = || blocked(p, u_nom, &v.obstacle, params.d_safe, l_ahead);
    let is_clear = || clear(p, u_nom, &v.obstacle, params.d_safe, l_ahead, params.eta_b, params.h_p);
    match (phase, kind) {
        (Phase::Nominal, _) => {
            if d <= params.d_act && v.approaching && is_blocked() {
                memory.side = side_on_entry(v, u_nom);
                memory.obstacle_id = Some(v.obstacle.id);
                Phase::Avoid
            } else {
                Phase::Nominal
            }
        }
        (Phase::Avoid, AutomatonKind::Sliding) => {
            if is_clear() || d >= params.d_off {
                Phase::Nominal
            } else if !v.approaching && d >= params.d_safe - params.h_close / 2.0 {
                memory.side = side_on_slide(v);
                Phase::Slide
            } else {
                Phase::Avoid
            }
        }
        (Phase::Avoid, AutomatonKind::Naive) => {
            if is_clear() || d >= params.d_off || !v.approaching {
                Phase::Nominal
            } else {
                Phase::Avoid
            }
        }
        (Phase::Slide, _) => {
            if is_clear() || d >= params.d_off {
                Phase::Nominal
            } else if v.sigma_p.abs() < FRAC_PI_2 - params.eps_sigma || d < params.d_safe - params.h_close {
                Phase::Avoid
            } else {
                Phase::Slide
            }
        }
    }
}
