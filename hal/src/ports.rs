//! The ports of one process in either channel layout, so the bridge and the control loop do not
//! care which one the configuration chose.
//!
//! - [`ChannelLayout::PerRobot`]: a state and a command service per robot; a HAL process may
//!   serve any subset of the fleet.
//! - [`ChannelLayout::Fleet`]: one state and one command service for the fleet; a sample holds
//!   one entry per robot in configuration order, each entry with its own sequence number. One
//!   HAL process serves every robot (two publishers of one fleet sample would overwrite each
//!   other's robots).
//!
//! Slots are robot indices in configuration order in both layouts. Nothing here allocates after
//! `open` (iceoryx2's per-loan allocation aside, see [`crate::channels::Publisher::send`]).

use crate::channels::{
    ChannelError, Channels, Loan, Publisher, SliceLoan, SlicePublisher, SliceSubscriber, Subscriber,
};
use crate::wire::{CommandMsg, StateMsg};
use formation_config::ChannelLayout;

/// The HAL's ports of one robot in the per-robot layout.
struct RobotPorts {
    states: Publisher<StateMsg>,
    commands: Subscriber<CommandMsg>,
    /// A state sample taken by [`HalPorts::loan_states`].
    loan: Option<Loan<StateMsg>>,
}

#[expect(clippy::large_enum_variant, reason = "one per process, never moved in a tick")]
enum HalKind {
    PerRobot {
        /// Indexed by slot; `None` for robots another HAL process serves.
        ports: Vec<Option<RobotPorts>>,
    },
    Fleet {
        states: SlicePublisher<StateMsg>,
        /// The next fleet sample, taken by [`HalPorts::loan_states`].
        loan: Option<SliceLoan<StateMsg>>,
        staged: Vec<StateMsg>,
        /// Per slot: staged since the last flush.
        fresh: Vec<bool>,
        dirty: bool,
        commands: SliceSubscriber<CommandMsg>,
        /// `(seq, stamp_ns)` of the last command taken per slot.
        last: Vec<(u64, u64)>,
    },
}

/// The HAL side: commands in, states out.
pub struct HalPorts {
    kind: HalKind,
    pending: Vec<Option<CommandMsg>>,
    /// Per slot: `publish_ns` of the last state published (0 before the first).
    published_ns: Vec<u64>,
}

impl HalPorts {
    /// Opens the ports of the robots `served` (slots into `fleet_ids`, the whole fleet in
    /// configuration order). The fleet layout requires `served` to be the whole fleet.
    pub fn open(
        channels: &Channels,
        layout: ChannelLayout,
        fleet_ids: &[&str],
        served: &[usize],
    ) -> Result<Self, ChannelError> {
        let n = fleet_ids.len();
        if let Some(&bad) = served.iter().find(|&&s| s >= n) {
            return Err(ChannelError::Layout(format!("robot slot {bad} is outside the fleet of {n}")));
        }
        let kind = match layout {
            ChannelLayout::PerRobot => {
                let mut ports: Vec<Option<_>> = (0..n).map(|_| None).collect();
                for &slot in served {
                    let id = fleet_ids[slot];
                    ports[slot] = Some(RobotPorts {
                        states: channels.state_publisher(id)?,
                        commands: channels.command_subscriber(id)?,
                        loan: None,
                    });
                }
                HalKind::PerRobot { ports }
            }
            ChannelLayout::Fleet => {
                let mut all = served.to_vec();
                all.sort_unstable();
                all.dedup();
                if all.len() != n {
                    return Err(ChannelError::Layout(format!(
                        "channel_layout = \"fleet\": one HAL process serves every robot of the fleet ({n}), not {}",
                        all.len()
                    )));
                }
                HalKind::Fleet {
                    states: channels.fleet_state_publisher(n)?,
                    loan: None,
                    staged: vec![StateMsg::default(); n],
                    fresh: vec![false; n],
                    dirty: false,
                    commands: channels.fleet_command_subscriber(n)?,
                    last: vec![(0, 0); n],
                }
            }
        };
        Ok(Self { kind, pending: vec![None; n], published_ns: vec![0; n] })
    }

    /// Takes the commands that arrived since the last call; [`HalPorts::take_command`] hands
    /// them out.
    pub fn receive_commands(&mut self) -> Result<(), ChannelError> {
        match &mut self.kind {
            HalKind::PerRobot { ports } => {
                for (slot, port) in ports.iter().enumerate() {
                    if let Some(RobotPorts { commands, .. }) = port
                        && let Some(c) = commands.newest()?
                    {
                        self.pending[slot] = Some(c);
                    }
                }
            }
            HalKind::Fleet { commands, last, .. } => {
                let Some(sample) = commands.newest()? else { return Ok(()) };
                let payload = sample.payload();
                for (slot, c) in payload.iter().enumerate() {
                    // The loop's core wrote these lines (see `LoopPorts::receive_states`).
                    if let Some(ahead) = payload.get(slot + PREFETCH_AHEAD) {
                        crate::prefetch::for_read(ahead);
                    }
                    // A never-written entry has seq 0; a restarted loop counts from 1 again,
                    // so (seq, stamp) is compared for equality, not order.
                    if c.seq != 0 && (c.seq, c.stamp_ns) != last[slot] {
                        last[slot] = (c.seq, c.stamp_ns);
                        self.pending[slot] = Some(*c);
                    }
                }
            }
        }
        Ok(())
    }

    /// The newest command of `slot` received and not yet taken.
    pub fn take_command(&mut self, slot: usize) -> Option<CommandMsg> {
        self.pending.get_mut(slot)?.take()
    }

    /// `publish_ns` of the last state published for `slot` (0 before the first; in the fleet
    /// layout, set by [`HalPorts::flush_states`]).
    pub fn published_ns(&self, slot: usize) -> u64 {
        self.published_ns.get(slot).copied().unwrap_or(0)
    }

    /// True when the command received for `slot` and not yet taken was computed from the last
    /// state published for it (its `state_publish_ns` is that state's `publish_ns`).
    pub fn answered(&self, slot: usize) -> bool {
        let published = self.published_ns(slot);
        published != 0 && self.pending.get(slot).copied().flatten().is_some_and(|c| c.state_publish_ns == published)
    }

    /// Publishes (per-robot layout) or stages (fleet layout) the state of `slot`.
    pub fn put_state(&mut self, slot: usize, state: StateMsg) -> Result<(), ChannelError> {
        match &mut self.kind {
            HalKind::PerRobot { ports } => {
                if let Some(Some(RobotPorts { states, loan, .. })) = ports.get_mut(slot) {
                    let loan = match loan.take() {
                        Some(l) => l,
                        None => states.loan()?,
                    };
                    loan.send(state)?;
                    self.published_ns[slot] = state.publish_ns;
                }
            }
            HalKind::Fleet { staged, fresh, dirty, .. } => {
                if let Some(s) = staged.get_mut(slot) {
                    *s = state;
                    fresh[slot] = true;
                    *dirty = true;
                }
            }
        }
        Ok(())
    }

    /// Loans the state samples of the next publication now (for example right after a step,
    /// so that the next one does not wait for the loans between stamping its states and
    /// sending them). Loans already held are kept.
    pub fn loan_states(&mut self) -> Result<(), ChannelError> {
        match &mut self.kind {
            HalKind::PerRobot { ports } => {
                for RobotPorts { states, loan, .. } in ports.iter_mut().flatten() {
                    if loan.is_none() {
                        *loan = Some(states.loan()?);
                    }
                }
            }
            HalKind::Fleet { states, loan, .. } => {
                if loan.is_none() {
                    *loan = Some(states.loan()?);
                }
            }
        }
        Ok(())
    }

    /// Publishes the staged fleet sample if any state changed (fleet layout; a no-op per robot),
    /// into the sample of [`HalPorts::loan_states`] if it was called.
    ///
    /// The states staged since the last flush get the time of this publication as `publish_ns`
    /// (never earlier than the time they were staged with); the others keep theirs, so the
    /// loop does not take a re-sent state for a new one.
    pub fn flush_states(&mut self) -> Result<(), ChannelError> {
        if let HalKind::Fleet { states, loan, staged, fresh, dirty, .. } = &mut self.kind
            && std::mem::take(dirty)
        {
            let loan = match loan.take() {
                Some(l) => l,
                None => states.loan()?,
            };
            let now = crate::clock::now_ns();
            for ((s, f), published) in staged.iter_mut().zip(fresh.iter_mut()).zip(self.published_ns.iter_mut()) {
                if std::mem::take(f) {
                    s.publish_ns = s.publish_ns.max(now);
                    *published = s.publish_ns;
                }
            }
            loan.send_copy(staged)?;
        }
        Ok(())
    }
}

/// How many entries ahead [`LoopPorts::receive_states`] and [`HalPorts::receive_commands`]
/// prefetch a fleet sample.
const PREFETCH_AHEAD: usize = 8;

#[expect(clippy::large_enum_variant, reason = "one per process, never moved in a tick")]
enum LoopKind {
    PerRobot {
        states: Vec<Subscriber<StateMsg>>,
        commands: Vec<Publisher<CommandMsg>>,
        /// Per robot: a sample taken by [`LoopPorts::loan_commands`].
        loans: Vec<Option<Loan<CommandMsg>>>,
    },
    Fleet {
        states: SliceSubscriber<StateMsg>,
        commands: SlicePublisher<CommandMsg>,
        loan: Option<SliceLoan<CommandMsg>>,
    },
}

/// The control side: states in, commands out, for every robot of the fleet.
pub struct LoopPorts {
    kind: LoopKind,
}

impl LoopPorts {
    /// Opens the ports of every robot (`ids` in configuration order).
    pub fn open(channels: &Channels, layout: ChannelLayout, ids: &[&str]) -> Result<Self, ChannelError> {
        // Publishing asks for the command sample's lines with intent to write: the CPU is asked
        // whether it can here, at start-up, not in the first tick.
        crate::prefetch::init();
        let kind = match layout {
            ChannelLayout::PerRobot => LoopKind::PerRobot {
                states: ids.iter().map(|id| channels.state_subscriber(id)).collect::<Result<_, _>>()?,
                commands: ids.iter().map(|id| channels.command_publisher(id)).collect::<Result<_, _>>()?,
                loans: ids.iter().map(|_| None).collect(),
            },
            ChannelLayout::Fleet => LoopKind::Fleet {
                states: channels.fleet_state_subscriber(ids.len())?,
                commands: channels.fleet_command_publisher(ids.len())?,
                loan: None,
            },
        };
        Ok(Self { kind })
    }

    /// Calls `f(slot, state)` with the states that arrived since the last call. Per robot these
    /// are only new samples; with the fleet layout every entry of a new sample is passed (each
    /// with its own sequence number: the caller skips the ones it has seen).
    #[inline]
    pub fn receive_states(&mut self, mut f: impl FnMut(usize, &StateMsg)) -> Result<(), ChannelError> {
        match &self.kind {
            LoopKind::PerRobot { states, .. } => {
                for (slot, subscriber) in states.iter().enumerate() {
                    if let Some(s) = subscriber.newest()? {
                        f(slot, &s);
                    }
                }
            }
            LoopKind::Fleet { states, .. } => {
                if let Some(sample) = states.newest()? {
                    let payload = sample.payload();
                    for (slot, s) in payload.iter().enumerate() {
                        // The HAL's core wrote these lines: ask for the entries a few robots
                        // ahead now, so that reading them does not wait for each miss in turn.
                        if let Some(ahead) = payload.get(slot + PREFETCH_AHEAD) {
                            crate::prefetch::for_read(ahead);
                        }
                        f(slot, s);
                    }
                }
            }
        }
        Ok(())
    }

    /// Loans the samples of the next [`LoopPorts::publish_commands`] now, for example while
    /// waiting for states, so that publishing then does not wait for the loans. Loans already
    /// held are kept.
    pub fn loan_commands(&mut self) -> Result<(), ChannelError> {
        match &mut self.kind {
            LoopKind::PerRobot { commands, loans, .. } => {
                for (publisher, loan) in commands.iter().zip(loans.iter_mut()) {
                    if loan.is_none() {
                        *loan = Some(publisher.loan()?);
                    }
                }
            }
            LoopKind::Fleet { commands, loan, .. } => {
                if loan.is_none() {
                    *loan = Some(commands.loan()?);
                }
            }
        }
        Ok(())
    }

    /// Publishes one command per robot, `command(slot)` written straight into shared memory
    /// (into the samples of [`LoopPorts::loan_commands`] if it was called).
    #[inline]
    pub fn publish_commands(&mut self, mut command: impl FnMut(usize) -> CommandMsg) -> Result<(), ChannelError> {
        match &mut self.kind {
            LoopKind::PerRobot { commands, loans, .. } => {
                for (slot, (publisher, loan)) in commands.iter().zip(loans.iter_mut()).enumerate() {
                    let loan = match loan.take() {
                        Some(l) => l,
                        None => publisher.loan()?,
                    };
                    loan.send(command(slot))?;
                }
            }
            LoopKind::Fleet { commands, loan, .. } => {
                let loan = match loan.take() {
                    Some(l) => l,
                    None => commands.loan()?,
                };
                loan.send_with(command)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64, x: f64) -> StateMsg {
        StateMsg { seq, publish_ns: seq, x, ..Default::default() }
    }

    /// State samples `hal` holds on loan.
    fn held_state_loans(hal: &HalPorts) -> usize {
        match &hal.kind {
            HalKind::PerRobot { ports } => ports.iter().flatten().filter(|p| p.loan.is_some()).count(),
            HalKind::Fleet { loan, .. } => usize::from(loan.is_some()),
        }
    }

    fn command(seq: u64, left: f64) -> CommandMsg {
        CommandMsg { seq, stamp_ns: seq, left, ..Default::default() }
    }

    fn round_trip(layout: ChannelLayout, tag: &str) {
        let fleet = format!("{tag}{}", std::process::id());
        let ids = ["a", "b", "c"];
        let hal_ch = Channels::open(&fleet, &format!("{tag}-hal")).unwrap();
        let loop_ch = Channels::open(&fleet, &format!("{tag}-loop")).unwrap();
        let mut hal = HalPorts::open(&hal_ch, layout, &ids, &[0, 1, 2]).unwrap();
        let mut ctl = LoopPorts::open(&loop_ch, layout, &ids).unwrap();

        // Loaned ahead, twice: one sample per served robot (per robot) or one for the fleet,
        // kept by the second call; the states below go out in them.
        hal.loan_states().unwrap();
        hal.loan_states().unwrap();
        let per_robot = layout == ChannelLayout::PerRobot;
        assert_eq!(held_state_loans(&hal), if per_robot { 3 } else { 1 });

        // States of robots 0 and 2 only: robot 1 must not appear as new (per robot) or must
        // keep seq 0 (fleet).
        let before_flush = crate::clock::now_ns();
        hal.put_state(0, state(1, 10.0)).unwrap();
        hal.put_state(2, state(1, 12.0)).unwrap();
        hal.flush_states().unwrap();
        // Used: only robot 1's (per robot; it published nothing) is still held.
        assert_eq!(held_state_loans(&hal), if per_robot { 1 } else { 0 });
        let mut seen = Vec::new();
        let mut published = Vec::new();
        ctl.receive_states(|slot, s| {
            seen.push((slot, s.seq, s.x));
            published.push(s.publish_ns);
        })
        .unwrap();
        if layout == ChannelLayout::Fleet {
            // The fleet sample's new states carry the time it was published; robot 1's
            // never-written entry keeps 0.
            assert!(published[0] >= before_flush && published[0] == published[2], "{published:?}");
            assert_eq!(published[1], 0);
        }
        seen.retain(|&(_, seq, _)| seq != 0);
        assert_eq!(seen, [(0, 1, 10.0), (2, 1, 12.0)]);

        // Robots 0 and 2 get commands answering their states, robot 1 one that does not.
        let published: Vec<u64> = (0..3).map(|s| hal.published_ns(s)).collect();
        assert!(published[0] != 0 && published[1] == 0 && published[2] != 0, "{published:?}");
        ctl.publish_commands(|slot| CommandMsg { state_publish_ns: published[slot], ..command(1, slot as f64) })
            .unwrap();
        assert!((0..3).all(|s| !hal.answered(s)), "nothing received yet");
        hal.receive_commands().unwrap();
        assert_eq!((0..3).map(|s| hal.answered(s)).collect::<Vec<_>>(), [true, false, true]);
        let got: Vec<_> = (0..3).map(|s| hal.take_command(s).map(|c| c.left)).collect();
        assert_eq!(got, [Some(0.0), Some(1.0), Some(2.0)]);
        assert!((0..3).all(|s| !hal.answered(s)), "taken");
        // Loaned ahead (twice: the second keeps the first loans): nothing is published until
        // the commands are written, then they are.
        ctl.loan_commands().unwrap();
        ctl.loan_commands().unwrap();
        hal.receive_commands().unwrap();
        assert!((0..3).all(|s| hal.take_command(s).is_none()));
        ctl.publish_commands(|slot| command(2, 10.0 + slot as f64)).unwrap();
        hal.receive_commands().unwrap();
        let got: Vec<_> = (0..3).map(|s| hal.take_command(s).map(|c| c.left)).collect();
        assert_eq!(got, [Some(10.0), Some(11.0), Some(12.0)]);
        // Taken once; nothing new arrives without a new sample.
        hal.receive_commands().unwrap();
        assert!((0..3).all(|s| hal.take_command(s).is_none()));
    }

    #[test]
    fn per_robot_layout_round_trip() {
        round_trip(ChannelLayout::PerRobot, "pr");
    }

    #[test]
    fn fleet_layout_round_trip() {
        round_trip(ChannelLayout::Fleet, "fl");
    }

    #[test]
    fn fleet_layout_needs_one_hal_for_every_robot() {
        let fleet = format!("fs{}", std::process::id());
        let ch = Channels::open(&fleet, "fs-hal").unwrap();
        let err = HalPorts::open(&ch, ChannelLayout::Fleet, &["a", "b"], &[1]).err().expect("partial fleet HAL");
        assert!(err.to_string().contains("serves every robot"), "{err}");
        // The per-robot layout serves any subset.
        assert!(HalPorts::open(&ch, ChannelLayout::PerRobot, &["a", "b"], &[1]).is_ok());
    }
}
