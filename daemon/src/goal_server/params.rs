//! Run-time parameters over the MAVLink parameter protocol: formation slots, spacing, speed
//! limits and gains, validated as the configuration is.
//!
//! Names (at most 16 characters): fleet-wide `FORM_SPACING` (scale of every slot distance),
//! `NAV_SPEED_MAX`, `FOLL_SPEED_MAX`, `NAV_GAIN`, `FORM_K_L`, `FORM_K_PSI`, `FORM_K_LL`,
//! `OBS_D_SAFE`, `OBS_D_ACT`, `OBS_D_OFF`, `SLIDE_SPEED`, `SLIDE_K_S`; per follower with robot
//! index `k` (the order of `[[robots]]`): `F<k>_L_D` and `F<k>_PSI_D` (l-psi) or `F<k>_L13_D`
//! and `F<k>_L23_D` (l-l).

use formation_config::{Config, RobotConfig, Role};
use formation_control::angle::wrap;
use formation_control::automaton::FormationSpec;
use formation_control::params::Params;

/// One named parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Key {
    Spacing,
    LeaderSpeed,
    FollowerSpeed,
    NavGain,
    KL,
    KPsi,
    KLl,
    DSafe,
    DAct,
    DOff,
    SlideSpeed,
    SlideKs,
    SlotL(usize),
    SlotPsi(usize),
    SlotL13(usize),
    SlotL23(usize),
}

/// The parameter state of the fleet: base slots, the spacing scale, per-robot parameters.
#[derive(Debug, Clone)]
pub struct ParamTable {
    keys: Vec<(String, Key)>,
    params: Vec<Params>,
    base_slots: Vec<Option<FormationSpec>>,
    spacing: f64,
    robots: Vec<RobotConfig>,
    roles: Vec<Role>,
    /// The longest slot distance that fits the map, m.
    longest_slot: f64,
    /// The control loop's period, s (the gains' bound).
    period: f64,
}

/// The effect of an accepted PARAM_SET.
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    /// Robots whose parameters changed.
    pub params: Vec<(usize, Params)>,
    /// Followers whose slots changed.
    pub slots: Vec<(usize, FormationSpec)>,
}

fn positive(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("{name} must be a finite positive number, got {v}")) }
}

impl ParamTable {
    /// The table of a configuration.
    pub fn new(cfg: &Config) -> Self {
        let mut keys: Vec<(String, Key)> = [
            ("FORM_SPACING", Key::Spacing),
            ("NAV_SPEED_MAX", Key::LeaderSpeed),
            ("FOLL_SPEED_MAX", Key::FollowerSpeed),
            ("NAV_GAIN", Key::NavGain),
            ("FORM_K_L", Key::KL),
            ("FORM_K_PSI", Key::KPsi),
            ("FORM_K_LL", Key::KLl),
            ("OBS_D_SAFE", Key::DSafe),
            ("OBS_D_ACT", Key::DAct),
            ("OBS_D_OFF", Key::DOff),
            ("SLIDE_SPEED", Key::SlideSpeed),
            ("SLIDE_K_S", Key::SlideKs),
        ]
        .iter()
        .map(|(n, k)| (n.to_string(), *k))
        .collect();
        let mut base_slots = Vec::new();
        for (i, r) in cfg.robots.iter().enumerate() {
            base_slots.push(r.formation.map(|f| f.spec));
            match r.formation.map(|f| f.spec) {
                Some(FormationSpec::LPsi(_)) => {
                    keys.push((format!("F{i}_L_D"), Key::SlotL(i)));
                    keys.push((format!("F{i}_PSI_D"), Key::SlotPsi(i)));
                }
                Some(FormationSpec::Ll(_)) => {
                    keys.push((format!("F{i}_L13_D"), Key::SlotL13(i)));
                    keys.push((format!("F{i}_L23_D"), Key::SlotL23(i)));
                }
                None => {}
            }
        }
        Self {
            keys,
            params: cfg.robots.iter().map(|r| r.params).collect(),
            base_slots,
            spacing: 1.0,
            robots: cfg.robots.clone(),
            roles: cfg.robots.iter().map(|r| r.role).collect(),
            longest_slot: formation_config::ranges::max_slot_distance(&cfg.map.bounds),
            period: cfg.control.period(),
        }
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// True without parameters.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Name of parameter `index`.
    pub fn name(&self, index: usize) -> Option<&str> {
        self.keys.get(index).map(|(n, _)| n.as_str())
    }

    /// Index of the parameter called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.keys.iter().position(|(n, _)| n == name)
    }

    fn first(&self, role: Role) -> Option<&Params> {
        self.roles.iter().position(|r| *r == role).map(|i| &self.params[i])
    }

    /// Current value of parameter `index`.
    pub fn value(&self, index: usize) -> Option<f64> {
        let key = self.keys.get(index)?.1;
        let any = &self.params[0];
        Some(match key {
            Key::Spacing => self.spacing,
            Key::LeaderSpeed => self.first(Role::Leader).unwrap_or(any).robot.max_point_speed,
            Key::FollowerSpeed => self.first(Role::Follower).unwrap_or(any).robot.max_point_speed,
            Key::NavGain => any.nav.c1,
            Key::KL => any.formation.k_l,
            Key::KPsi => any.formation.k_psi,
            Key::KLl => any.formation.k_ll,
            Key::DSafe => any.obstacle.d_safe,
            Key::DAct => any.obstacle.d_act,
            Key::DOff => any.obstacle.d_off,
            Key::SlideSpeed => any.slide.speed,
            Key::SlideKs => any.slide.k_s,
            Key::SlotL(i) => match self.base_slots[i] {
                Some(FormationSpec::LPsi(s)) => s.l_d,
                _ => return None,
            },
            Key::SlotPsi(i) => match self.base_slots[i] {
                Some(FormationSpec::LPsi(s)) => s.psi_d,
                _ => return None,
            },
            Key::SlotL13(i) => match self.base_slots[i] {
                Some(FormationSpec::Ll(s)) => s.l13_d,
                _ => return None,
            },
            Key::SlotL23(i) => match self.base_slots[i] {
                Some(FormationSpec::Ll(s)) => s.l23_d,
                _ => return None,
            },
        })
    }

    /// The slot of follower `i` with the spacing applied.
    pub fn effective_slot(&self, i: usize) -> Option<FormationSpec> {
        self.base_slots[i].map(|s| match s {
            FormationSpec::LPsi(mut p) => {
                p.l_d *= self.spacing;
                FormationSpec::LPsi(p)
            }
            FormationSpec::Ll(mut p) => {
                p.l13_d *= self.spacing;
                p.l23_d *= self.spacing;
                FormationSpec::Ll(p)
            }
        })
    }

    /// Validates and applies `value` to parameter `name`; returns what changed, or why not.
    pub fn set(&mut self, name: &str, value: f64) -> Result<Change, String> {
        let index = self.index_of(name).ok_or_else(|| format!("unknown parameter {name}"))?;
        let key = self.keys[index].1;
        if !value.is_finite() {
            return Err(format!("{name} must be finite, got {value}"));
        }
        let mut next = self.clone();
        let all = |t: &mut ParamTable, f: &dyn Fn(&mut Params)| t.params.iter_mut().for_each(f);
        match key {
            Key::Spacing => {
                positive(name, value)?;
                next.spacing = value;
            }
            Key::LeaderSpeed | Key::FollowerSpeed => {
                positive(name, value)?;
                let role = if key == Key::LeaderSpeed { Role::Leader } else { Role::Follower };
                for (p, r) in next.params.iter_mut().zip(&self.roles) {
                    if *r == role {
                        p.robot.max_point_speed = value;
                    }
                }
            }
            Key::NavGain => {
                positive(name, value)?;
                all(&mut next, &|p| {
                    p.nav.c1 = value;
                    p.nav.c2 = value;
                });
            }
            Key::KL => {
                positive(name, value)?;
                all(&mut next, &|p| p.formation.k_l = value);
            }
            Key::KPsi => {
                positive(name, value)?;
                all(&mut next, &|p| p.formation.k_psi = value);
            }
            Key::KLl => {
                positive(name, value)?;
                all(&mut next, &|p| p.formation.k_ll = value);
            }
            Key::DSafe => {
                positive(name, value)?;
                all(&mut next, &|p| p.obstacle.d_safe = value);
            }
            Key::DAct => {
                positive(name, value)?;
                all(&mut next, &|p| p.obstacle.d_act = value);
            }
            Key::DOff => {
                positive(name, value)?;
                all(&mut next, &|p| p.obstacle.d_off = value);
            }
            Key::SlideSpeed => {
                positive(name, value)?;
                all(&mut next, &|p| p.slide.speed = value);
            }
            Key::SlideKs => {
                positive(name, value)?;
                all(&mut next, &|p| p.slide.k_s = value);
            }
            Key::SlotL(i) | Key::SlotPsi(i) | Key::SlotL13(i) | Key::SlotL23(i) => {
                let slot = next.base_slots[i].as_mut().ok_or_else(|| format!("{name}: robot {i} has no slot"))?;
                match (key, slot) {
                    (Key::SlotL(_), FormationSpec::LPsi(s)) => {
                        positive(name, value)?;
                        s.l_d = value;
                    }
                    (Key::SlotPsi(_), FormationSpec::LPsi(s)) => s.psi_d = wrap(value),
                    (Key::SlotL13(_), FormationSpec::Ll(s)) => {
                        positive(name, value)?;
                        s.l13_d = value;
                    }
                    (Key::SlotL23(_), FormationSpec::Ll(s)) => {
                        positive(name, value)?;
                        s.l23_d = value;
                    }
                    _ => return Err(format!("{name} does not match robot {i}'s formation")),
                }
            }
        }
        next.check()?;
        let change = Change {
            params: (0..self.params.len())
                .filter(|&i| next.params[i] != self.params[i])
                .map(|i| (i, next.params[i]))
                .collect(),
            slots: (0..self.params.len())
                .filter(|&i| next.effective_slot(i) != self.effective_slot(i))
                .filter_map(|i| next.effective_slot(i).map(|s| (i, s)))
                .collect(),
        };
        *self = next;
        Ok(change)
    }

    /// The checks the configuration makes, for the whole table: the ranges of
    /// [`formation_config::ranges`], the obstacle distances' order, the slots' spacing and
    /// their fit in the map.
    fn check(&self) -> Result<(), String> {
        for p in &self.params {
            formation_config::ranges::check_params(p, self.period).map_err(|e| format!("{} {}", e.param, e.message))?;
        }
        for i in 0..self.params.len() {
            let Some(slot) = self.effective_slot(i) else { continue };
            let (least, top) = (self.params[i].slide.min_follower_speed, self.params[i].robot.max_point_speed);
            if top < least {
                return Err(format!("F{i} FOLL_SPEED_MAX {top:.2} < slide min {least:.2} m/s"));
            }
            let d = formation_config::slots::longest_distance(&slot);
            if d.is_nan() || d > self.longest_slot {
                return Err(format!("F{i} slot {d:.1} m > map {:.1} m", self.longest_slot));
            }
        }
        for p in &self.params {
            let o = &p.obstacle;
            if o.d_act <= o.d_safe {
                return Err(format!("needs OBS_D_ACT > OBS_D_SAFE {:.2}", o.d_safe));
            }
            if o.d_off <= o.d_act {
                return Err(format!("needs OBS_D_OFF > OBS_D_ACT {:.2}", o.d_act));
            }
        }
        if let Some(p) = formation_config::slots::slot_problem(&self.robots, |i| self.effective_slot(i)) {
            return Err(p.short());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spacing_scales_slots_and_is_validated() {
        let cfg = formation_config::embedded_default().unwrap();
        let mut t = ParamTable::new(&cfg);
        assert!(t.index_of("F1_L_D").is_some() && t.index_of("FORM_SPACING").is_some());
        let c = t.set("FORM_SPACING", 1.5).unwrap();
        assert_eq!(c.slots.len(), 3);
        match t.effective_slot(3).unwrap() {
            FormationSpec::LPsi(s) => assert!((s.l_d - 2.4).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
        assert!(t.set("FORM_SPACING", 0.2).unwrap_err().contains("slot 0.20 m < 0.86 m"));
        assert!(t.set("FORM_SPACING", f64::NAN).is_err());
        assert!(t.set("OBS_D_ACT", 0.3).unwrap_err().contains("OBS_D_ACT > OBS_D_SAFE"));
        assert!(t.set("NO_SUCH", 1.0).is_err());
        assert_eq!(t.value(t.index_of("FORM_SPACING").unwrap()), Some(1.5), "a rejected set leaves the table alone");
        let c = t.set("NAV_SPEED_MAX", 0.3).unwrap();
        assert_eq!(c.params.len(), 1);
    }

    #[test]
    fn values_outside_the_physical_ranges_are_refused() {
        let cfg = formation_config::embedded_default().unwrap();
        let mut t = ParamTable::new(&cfg);
        let refused = [
            ("F1_L_D", 10.0, None),
            ("F1_L_D", 1000.0, Some("F1 slot 1000.0 m > map 34.0 m")),
            ("NAV_GAIN", 1e-30, Some("NAV_GAIN 0.000000000000000000000000000001 is outside 0.050 to 20.000 1/s")),
            ("FORM_SPACING", 1e38, Some("> map 34.0 m")),
            ("SLIDE_SPEED", 1.4e-45, Some("SLIDE_SPEED")),
            ("OBS_D_SAFE", 1e-30, Some("OBS_D_SAFE")),
            ("NAV_SPEED_MAX", 5.0, Some("outside 0.010 to 0.841 m/s")),
            // Below the slide's least follower speed (0.10 m/s): the slide law had no speed.
            ("FOLL_SPEED_MAX", 0.08, Some("FOLL_SPEED_MAX 0.08 < slide min 0.10 m/s")),
            ("FOLL_SPEED_MAX", 0.10, None),
        ];
        for (name, v, why) in refused {
            let before = t.value(t.index_of(name).unwrap());
            match (t.set(name, v), why) {
                (Err(e), Some(w)) => assert!(e.contains(w), "{name} = {v}: {e}"),
                (Ok(_), None) => {}
                (r, w) => panic!("{name} = {v}: {r:?}, expected {w:?}"),
            }
            if why.is_some() {
                assert_eq!(t.value(t.index_of(name).unwrap()), before, "{name} left alone");
            }
        }
    }
}
