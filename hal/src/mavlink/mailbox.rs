//! Lock-free single-writer cells between the real-time thread and a link thread: the newest
//! value wins, reading and writing never block or allocate.
//!
//! [`SeqCell`] is a seqlock made of atomics only (no `unsafe`): the writer makes the sequence
//! odd, stores the words, makes it even again; a reader retries a few times when it raced a
//! write and otherwise gives up for this call (the next call sees the value).

use crate::backend::{BackendState, Health, ObstacleReading};
use formation_control::kinematics::{Pose, Twist};
use formation_control::safety::{Boundary, BoundarySet, MAX_BOUNDARIES};
use formation_control::vec2::Vec2;
use std::sync::atomic::{AtomicU8, AtomicU32, AtomicU64, Ordering, fence};

/// Reads that raced a write are retried this many times before giving up.
const READ_ATTEMPTS: usize = 8;

/// A seqlock of `N` 64-bit words with one writer and any number of readers.
#[derive(Debug)]
pub struct SeqCell<const N: usize> {
    seq: AtomicU32,
    words: [AtomicU64; N],
}

impl<const N: usize> Default for SeqCell<N> {
    fn default() -> Self {
        Self { seq: AtomicU32::new(0), words: std::array::from_fn(|_| AtomicU64::new(0)) }
    }
}

impl<const N: usize> SeqCell<N> {
    /// Stores `words`. Only one thread may write a given cell.
    pub fn write(&self, words: [u64; N]) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (cell, w) in self.words.iter().zip(words) {
            cell.store(w, Ordering::Relaxed);
        }
        // Skip 0 on wrap-around: 0 means "never written".
        let next = match s.wrapping_add(2) {
            0 => 2,
            n => n,
        };
        self.seq.store(next, Ordering::Release);
    }

    /// The newest value with its sequence number (even, non-zero, changes on every write), or
    /// `None` if never written or a write was in progress on every attempt.
    pub fn read(&self) -> Option<(u32, [u64; N])> {
        for _ in 0..READ_ATTEMPTS {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 == 0 {
                return None;
            }
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let words = std::array::from_fn(|i| self.words[i].load(Ordering::Relaxed));
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return Some((s1, words));
            }
        }
        None
    }
}

/// What the real-time side asks of one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Desired {
    /// Drive at this (finite) forward speed and counter-clockwise yaw rate.
    Drive(Twist),
    /// Stop: explicit zero velocity (and HOLD if configured).
    Stop,
}

/// The command cell of one vehicle: written by [`crate::backend::Backend::write_command`] and
/// `stop`, read by the link thread.
#[derive(Debug, Default)]
pub struct CommandCell(SeqCell<3>);

const KIND_DRIVE: u64 = 1;
const KIND_STOP: u64 = 2;

impl CommandCell {
    /// Stores a command; a non-finite twist is stored as a stop.
    pub fn write(&self, desired: Desired) {
        match desired {
            Desired::Drive(t) if t.is_finite() => self.0.write([KIND_DRIVE, t.v.to_bits(), t.omega.to_bits()]),
            _ => self.0.write([KIND_STOP, 0, 0]),
        }
    }

    /// The newest command and its sequence number, if any was written.
    pub fn read(&self) -> Option<(u32, Desired)> {
        let (seq, [kind, v, omega]) = self.0.read()?;
        let t = Twist::new(f64::from_bits(v), f64::from_bits(omega));
        let d = if kind == KIND_DRIVE && t.is_finite() { Desired::Drive(t) } else { Desired::Stop };
        Some((seq, d))
    }
}

/// The state cell of one vehicle: written by the link thread, read by `take_state`.
#[derive(Debug, Default)]
pub struct StateCell(SeqCell<STATE_WORDS>);

/// Words of a state: 11 of pose, twist and obstacle, then the scan's range and count and three
/// words per piece.
const STATE_WORDS: usize = 13 + 3 * MAX_BOUNDARIES;

impl StateCell {
    /// Stores a state sample.
    pub fn write(&self, s: &BackendState) {
        let o = s.obstacle;
        let mut words = [0u64; STATE_WORDS];
        let head = [
            s.stamp_ns,
            s.pose.x.to_bits(),
            s.pose.y.to_bits(),
            s.pose.theta.to_bits(),
            s.twist.v.to_bits(),
            s.twist.omega.to_bits(),
            u64::from(o.is_some()),
            o.map_or(0, |o| u64::from(o.id)),
            o.map_or(0, |o| o.distance.to_bits()),
            o.map_or(0, |o| o.bearing.to_bits()),
            o.map_or(0, |o| o.radius.to_bits()),
            s.boundaries.range.to_bits(),
            s.boundaries.as_slice().len() as u64,
        ];
        words[..13].copy_from_slice(&head);
        for (k, b) in s.boundaries.as_slice().iter().enumerate() {
            words[13 + 3 * k] = b.distance.to_bits();
            words[14 + 3 * k] = b.normal.x.to_bits();
            words[15 + 3 * k] = b.normal.y.to_bits();
        }
        self.0.write(words);
    }

    /// The newest sample and its sequence number, if any was written.
    pub fn read(&self) -> Option<(u32, BackendState)> {
        let (seq, w) = self.0.read()?;
        let f = |i: usize| f64::from_bits(w[i]);
        let obstacle =
            (w[6] != 0).then(|| ObstacleReading { id: w[7] as u32, distance: f(8), bearing: f(9), radius: f(10) });
        let mut boundaries = BoundarySet::empty(f(11));
        for k in 0..(w[12] as usize).min(MAX_BOUNDARIES) {
            boundaries.offer(Boundary { distance: f(13 + 3 * k), normal: Vec2::new(f(14 + 3 * k), f(15 + 3 * k)) });
        }
        let state = BackendState {
            stamp_ns: w[0],
            pose: Pose { x: f(1), y: f(2), theta: f(3) },
            twist: Twist { v: f(4), omega: f(5) },
            obstacle,
            boundaries,
        };
        Some((seq, state))
    }
}

/// A [`Health`] in an atomic byte.
#[derive(Debug)]
pub struct HealthCell(AtomicU8);

impl Default for HealthCell {
    fn default() -> Self {
        Self(AtomicU8::new(1))
    }
}

impl HealthCell {
    /// Stores `h`.
    pub fn set(&self, h: Health) {
        let b = match h {
            Health::Ok => 0,
            Health::NotReady => 1,
            Health::LinkLost => 2,
            Health::Refused => 3,
        };
        self.0.store(b, Ordering::Relaxed);
    }

    /// The stored health (`NotReady` initially).
    pub fn get(&self) -> Health {
        match self.0.load(Ordering::Relaxed) {
            0 => Health::Ok,
            1 => Health::NotReady,
            2 => Health::LinkLost,
            _ => Health::Refused,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn command_cell_round_trip_and_non_finite_is_stop() {
        let c = CommandCell::default();
        assert!(c.read().is_none());
        c.write(Desired::Drive(Twist::new(0.3, -0.2)));
        let (s1, d) = c.read().unwrap();
        assert_eq!(d, Desired::Drive(Twist::new(0.3, -0.2)));
        c.write(Desired::Drive(Twist::new(f64::NAN, 0.0)));
        let (s2, d) = c.read().unwrap();
        assert_eq!(d, Desired::Stop);
        assert_ne!(s1, s2);
        c.write(Desired::Drive(Twist::new(0.1, f64::INFINITY)));
        assert_eq!(c.read().unwrap().1, Desired::Stop);
    }

    #[test]
    fn state_cell_round_trip() {
        let c = StateCell::default();
        let s = BackendState {
            stamp_ns: 123,
            pose: Pose { x: 1.0, y: -2.0, theta: 0.5 },
            twist: Twist::new(0.2, 0.1),
            obstacle: Some(ObstacleReading { id: 3, distance: 0.7, bearing: -1.0, radius: 1000.0 }),
            boundaries: {
                let mut b = BoundarySet::empty(3.0);
                b.offer(Boundary { distance: 0.7, normal: Vec2::new(0.6, -0.8) });
                b.offer(Boundary { distance: 0.2, normal: Vec2::new(0.0, 1.0) });
                b
            },
        };
        c.write(&s);
        assert_eq!(c.read().unwrap().1, s);
        let s2 = BackendState { obstacle: None, ..s };
        c.write(&s2);
        assert_eq!(c.read().unwrap().1, s2);
    }

    #[test]
    fn health_cell() {
        let h = HealthCell::default();
        assert_eq!(h.get(), Health::NotReady);
        for v in [Health::Ok, Health::LinkLost, Health::NotReady, Health::Refused] {
            h.set(v);
            assert_eq!(h.get(), v);
        }
    }

    #[test]
    fn concurrent_reads_never_tear() {
        let cell = Arc::new(SeqCell::<4>::default());
        let w = cell.clone();
        let writer = std::thread::spawn(move || {
            for i in 1..200_000u64 {
                w.write([i, i * 2, i * 3, i * 4]);
            }
        });
        while !writer.is_finished() {
            if let Some((_, [a, b, c, d])) = cell.read() {
                assert_eq!((b, c, d), (a * 2, a * 3, a * 4), "torn read");
            }
        }
        writer.join().unwrap();
        assert_eq!(cell.read().map(|(_, w)| w[0]), Some(199_999));
    }
}
