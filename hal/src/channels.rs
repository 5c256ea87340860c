//! The iceoryx2 services of a fleet, opened with one set of builder settings in every process.
//!
//! Publishers and subscribers of `ipc::Service` are not `Send`: use them on the thread that
//! opened them. Sending loans a shared-memory sample, writes it in place and publishes it
//! (zero copy); receiving drains to the newest sample.

use crate::services;
use crate::wire::{CommandMsg, StateMsg, StatusMsg};
use iceoryx2::node::NodeState;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::fmt::Debug;

/// Publishers per service (the HAL, plus a restarted one while the old one is cleaned up).
const MAX_PUBLISHERS: usize = 2;
/// Subscribers per service (the loop or bridge, plus observers such as `jitter` or tests).
const MAX_SUBSCRIBERS: usize = 4;
/// Nodes per service.
const MAX_NODES: usize = 8;
/// Samples a subscriber may buffer (ours take 1: the newest overwrites an unread one).
const BUFFER: usize = 4;
/// History of the state and command services: none. Both are published every period, so a
/// subscriber that joins late gets a fresh sample within one, and never a replayed one; and a
/// send without history skips iceoryx2's history bookkeeping (about a tenth of the bare ping's
/// round trip on the machine of BENCHMARKS.md).
const STREAM_HISTORY: usize = 0;
/// History of the status service: its last sample, so an observer sees the fleet at once.
const STATUS_HISTORY: usize = 1;

/// Why a channel could not be opened or used.
#[derive(Debug, thiserror::Error)]
pub enum ChannelError {
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node `{name}`: {source}")]
    Node {
        /// Node name.
        name: String,
        /// iceoryx2's error.
        source: iceoryx2::node::NodeCreationFailure,
    },
    /// A name is not a valid service or node name.
    #[error("invalid iceoryx2 name `{0}`")]
    Name(String),
    /// The service could not be opened or created.
    #[error("cannot open service `{service}`: {reason}")]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's error, rendered.
        reason: String,
    },
    /// A port could not be created.
    #[error("cannot create a port on `{service}`: {reason}")]
    Port {
        /// Service name.
        service: String,
        /// iceoryx2's error, rendered.
        reason: String,
    },
    /// Sending failed.
    #[error("send failed: {0}")]
    Send(String),
    /// Receiving failed.
    #[error("receive failed: {0}")]
    Receive(String),
    /// A fleet-wide sample does not hold one entry per robot: the processes run different
    /// fleet configurations.
    #[error(
        "`{service}` carries {got} robots, this configuration has {expected}: both processes must use the same fleet"
    )]
    FleetSize {
        /// Service name.
        service: String,
        /// Robots in this process's configuration.
        expected: usize,
        /// Entries in the sample.
        got: usize,
    },
    /// The channel layout does not allow what was asked.
    #[error("{0}")]
    Layout(String),
}

/// A typed publisher of one service.
pub struct Publisher<T: Debug + ZeroCopySend + Copy + 'static> {
    inner: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Publisher<T> {
    /// Loans a sample, writes `value` into shared memory and publishes it; returns how many
    /// subscribers it reached. Never blocks (safe overflow drops a slow subscriber's oldest).
    ///
    /// Note: iceoryx2 0.10 makes one small heap allocation per loaned sample (an `Rc` of the
    /// sample's shared state); see ARCHITECTURE.md.
    #[inline]
    pub fn send(&self, value: T) -> Result<usize, ChannelError> {
        self.loan()?.send(value)
    }

    /// Loans a sample to write and publish later with [`Loan::send`] (the loan is the costly
    /// part of a send: taking it ahead keeps it off a latency-critical path).
    #[inline]
    pub fn loan(&self) -> Result<Loan<T>, ChannelError> {
        Ok(Loan(self.inner.loan_uninit().map_err(|e| ChannelError::Send(e.to_string()))?))
    }
}

/// A sample loaned from a [`Publisher`], not yet written; dropping it returns it unpublished.
pub struct Loan<T: Debug + ZeroCopySend + Copy + 'static>(
    iceoryx2::sample_mut_uninit::SampleMutUninit<ipc::Service, core::mem::MaybeUninit<T>, ()>,
);

impl<T: Debug + ZeroCopySend + Copy + 'static> Loan<T> {
    /// Writes `value` into the sample and publishes it; returns how many subscribers it reached.
    #[inline]
    pub fn send(self, value: T) -> Result<usize, ChannelError> {
        self.0.write_payload(value).send().map_err(|e| ChannelError::Send(e.to_string()))
    }
}

/// A typed subscriber of one service.
pub struct Subscriber<T: Debug + ZeroCopySend + Copy + 'static> {
    inner: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Subscriber<T> {
    /// The newest sample, if one arrived since the last call. (After a publisher restart one
    /// last sample of the dead publisher may still come first, once.)
    #[inline]
    pub fn newest(&self) -> Result<Option<T>, ChannelError> {
        // The subscriber buffers one sample with safe overflow, so a new sample replaces an
        // unread one: one receive is the newest.
        Ok(self.inner.receive().map_err(|e| ChannelError::Receive(e.to_string()))?.map(|s| *s))
    }
}

/// A publisher of a fleet-wide service: each sample is one `T` per robot.
pub struct SlicePublisher<T: Debug + ZeroCopySend + Copy + 'static> {
    inner: iceoryx2::port::publisher::Publisher<ipc::Service, [T], ()>,
    len: usize,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> SlicePublisher<T> {
    /// Loans a sample of one entry per robot, fills entry `i` with `entry(i)` in shared memory
    /// and publishes it; returns how many subscribers it reached.
    #[inline]
    pub fn send_with(&self, entry: impl FnMut(usize) -> T) -> Result<usize, ChannelError> {
        self.loan()?.send_with(entry)
    }

    /// Loans a sample of one entry per robot to fill and publish later with
    /// [`SliceLoan::send_with`].
    #[inline]
    pub fn loan(&self) -> Result<SliceLoan<T>, ChannelError> {
        let sample = self.inner.loan_slice_uninit(self.len).map_err(|e| ChannelError::Send(e.to_string()))?;
        Ok(SliceLoan(sample))
    }

    /// Publishes a copy of `entries` (one per robot).
    #[inline]
    pub fn send_slice(&self, entries: &[T]) -> Result<usize, ChannelError> {
        self.loan()?.send_copy(entries)
    }
}

/// How many entries ahead [`SliceLoan::send_with`] asks for the lines it will write.
const WRITE_AHEAD: usize = 4;

/// A fleet-wide sample loaned from a [`SlicePublisher`], not yet written; dropping it returns
/// it unpublished.
pub struct SliceLoan<T: Debug + ZeroCopySend + Copy + 'static>(
    iceoryx2::sample_mut_uninit::SampleMutUninit<ipc::Service, [core::mem::MaybeUninit<T>], ()>,
);

impl<T: Debug + ZeroCopySend + Copy + 'static> SliceLoan<T> {
    /// Fills entry `i` with `entry(i)` in shared memory and publishes the sample; returns how
    /// many subscribers it reached.
    #[inline]
    pub fn send_with(mut self, mut entry: impl FnMut(usize) -> T) -> Result<usize, ChannelError> {
        let payload = self.0.payload_mut();
        for i in 0..payload.len() {
            // The subscriber's core last read these lines: ask to own the ones a few entries
            // ahead, so that the stores do not wait for each line in turn.
            if let Some(ahead) = payload.get(i + WRITE_AHEAD) {
                crate::prefetch::for_write(ahead);
            }
            payload[i].write(entry(i));
        }
        // SAFETY: the loop above wrote every entry of the payload.
        let sample = unsafe { self.0.assume_init() };
        sample.send().map_err(|e| ChannelError::Send(e.to_string()))
    }

    /// Publishes a copy of `entries`, which must hold one entry per robot; returns how many
    /// subscribers it reached.
    #[inline]
    pub fn send_copy(self, entries: &[T]) -> Result<usize, ChannelError> {
        let len = self.0.payload().len();
        if entries.len() != len {
            return Err(ChannelError::Send(format!("{} entries for a fleet sample of {len}", entries.len())));
        }
        self.0.write_from_slice(entries).send().map_err(|e| ChannelError::Send(e.to_string()))
    }
}

/// A received fleet-wide sample, read in place in shared memory.
pub type SliceSample<T> = iceoryx2::sample::Sample<ipc::Service, [T], ()>;

/// A subscriber of a fleet-wide service.
pub struct SliceSubscriber<T: Debug + ZeroCopySend + Copy + 'static> {
    inner: iceoryx2::port::subscriber::Subscriber<ipc::Service, [T], ()>,
    service: String,
    len: usize,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> SliceSubscriber<T> {
    /// The newest sample, if one arrived since the last call; an error if it does not hold one
    /// entry per robot.
    #[inline]
    pub fn newest(&self) -> Result<Option<SliceSample<T>>, ChannelError> {
        let Some(sample) = self.inner.receive().map_err(|e| ChannelError::Receive(e.to_string()))? else {
            return Ok(None);
        };
        if sample.payload().len() != self.len {
            return Err(ChannelError::FleetSize {
                service: self.service.clone(),
                expected: self.len,
                got: sample.payload().len(),
            });
        }
        Ok(Some(sample))
    }
}

/// The services of one fleet, seen from one process.
pub struct Channels {
    node: Node<ipc::Service>,
    fleet: String,
}

impl std::fmt::Debug for Channels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Channels").field("fleet", &self.fleet).finish()
    }
}

/// The iceoryx2 configuration every Formation process uses: iceoryx2's defaults (root under
/// `/tmp/iceoryx2`, shared memory in `/dev/shm`), without searching for a config file.
pub fn iceoryx_config() -> &'static Config {
    static CONFIG: std::sync::OnceLock<Config> = std::sync::OnceLock::new();
    CONFIG.get_or_init(Config::default)
}

/// Removes the resources of dead iceoryx2 nodes (after `kill -9`); returns how many were cleaned.
pub fn cleanup_stale_nodes() -> usize {
    let mut cleaned = 0;
    let _ = Node::<ipc::Service>::list(iceoryx_config(), |state| {
        if let NodeState::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            cleaned += 1;
        }
        CallbackProgression::Continue
    });
    cleaned
}

impl Channels {
    /// Opens a node named `node_name` for `fleet`, cleaning up dead nodes first.
    pub fn open(fleet: &str, node_name: &str) -> Result<Self, ChannelError> {
        let cleaned = cleanup_stale_nodes();
        if cleaned > 0 {
            tracing::info!(cleaned, "removed resources of dead iceoryx2 nodes");
        }
        let name = NodeName::new(node_name).map_err(|_| ChannelError::Name(node_name.to_string()))?;
        let node = NodeBuilder::new()
            .name(&name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .config(iceoryx_config())
            .create::<ipc::Service>()
            .map_err(|source| ChannelError::Node { name: node_name.to_string(), source })?;
        Ok(Self { node, fleet: fleet.to_string() })
    }

    /// The fleet name.
    pub fn fleet(&self) -> &str {
        &self.fleet
    }

    /// The builder of the publish-subscribe service `name` with payload `P` (one type, or a slice
    /// of one type per robot), with the settings every Formation process must agree on.
    fn builder<P: Debug + IceoryxSend + ?Sized + 'static>(
        &self,
        name: &str,
        history: usize,
    ) -> Result<iceoryx2::service::builder::publish_subscribe::Builder<P, (), ipc::Service>, ChannelError> {
        let sname = ServiceName::new(name).map_err(|_| ChannelError::Name(name.to_string()))?;
        Ok(self
            .node
            .service_builder(&sname)
            .publish_subscribe::<P>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(BUFFER)
            .history_size(history)
            .enable_safe_overflow(true))
    }

    fn service<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &str,
        history: usize,
    ) -> Result<PortFactory<ipc::Service, T, ()>, ChannelError> {
        self.builder::<T>(name, history)?
            .open_or_create()
            .map_err(|e| ChannelError::Service { service: name.to_string(), reason: e.to_string() })
    }

    fn slice_service<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &str,
    ) -> Result<PortFactory<ipc::Service, [T], ()>, ChannelError> {
        self.builder::<[T]>(name, STREAM_HISTORY)?
            .open_or_create()
            .map_err(|e| ChannelError::Service { service: name.to_string(), reason: e.to_string() })
    }

    fn publisher<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &str,
        history: usize,
    ) -> Result<Publisher<T>, ChannelError> {
        let f = self.service::<T>(name, history)?;
        let inner = f
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| ChannelError::Port { service: name.to_string(), reason: e.to_string() })?;
        Ok(Publisher { inner })
    }

    fn subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &str,
        history: usize,
    ) -> Result<Subscriber<T>, ChannelError> {
        let f = self.service::<T>(name, history)?;
        let inner = f
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| ChannelError::Port { service: name.to_string(), reason: e.to_string() })?;
        Ok(Subscriber { inner })
    }

    fn slice_publisher<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &str,
        len: usize,
    ) -> Result<SlicePublisher<T>, ChannelError> {
        let inner = self
            .slice_service::<T>(name)?
            .publisher_builder()
            .initial_max_slice_len(len)
            .max_loaned_samples(2)
            .create()
            .map_err(|e| ChannelError::Port { service: name.to_string(), reason: e.to_string() })?;
        Ok(SlicePublisher { inner, len })
    }

    fn slice_subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        name: &str,
        len: usize,
    ) -> Result<SliceSubscriber<T>, ChannelError> {
        let inner = self
            .slice_service::<T>(name)?
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| ChannelError::Port { service: name.to_string(), reason: e.to_string() })?;
        Ok(SliceSubscriber { inner, service: name.to_string(), len })
    }

    /// Publisher of every robot's state, `robots` entries per sample (fleet layout, HAL side).
    pub fn fleet_state_publisher(&self, robots: usize) -> Result<SlicePublisher<StateMsg>, ChannelError> {
        self.slice_publisher(&services::fleet_states(&self.fleet), robots)
    }

    /// Subscriber of every robot's state (fleet layout, control side).
    pub fn fleet_state_subscriber(&self, robots: usize) -> Result<SliceSubscriber<StateMsg>, ChannelError> {
        self.slice_subscriber(&services::fleet_states(&self.fleet), robots)
    }

    /// Publisher of every robot's command (fleet layout, control side).
    pub fn fleet_command_publisher(&self, robots: usize) -> Result<SlicePublisher<CommandMsg>, ChannelError> {
        self.slice_publisher(&services::fleet_commands(&self.fleet), robots)
    }

    /// Subscriber of every robot's command (fleet layout, HAL side).
    pub fn fleet_command_subscriber(&self, robots: usize) -> Result<SliceSubscriber<CommandMsg>, ChannelError> {
        self.slice_subscriber(&services::fleet_commands(&self.fleet), robots)
    }

    /// Publisher of a robot's state (HAL side).
    pub fn state_publisher(&self, robot: &str) -> Result<Publisher<StateMsg>, ChannelError> {
        self.publisher(&services::state(&self.fleet, robot), STREAM_HISTORY)
    }

    /// Subscriber of a robot's state (control side).
    pub fn state_subscriber(&self, robot: &str) -> Result<Subscriber<StateMsg>, ChannelError> {
        self.subscriber(&services::state(&self.fleet, robot), STREAM_HISTORY)
    }

    /// Publisher of a robot's command (control side).
    pub fn command_publisher(&self, robot: &str) -> Result<Publisher<CommandMsg>, ChannelError> {
        self.publisher(&services::command(&self.fleet, robot), STREAM_HISTORY)
    }

    /// Subscriber of a robot's command (HAL side).
    pub fn command_subscriber(&self, robot: &str) -> Result<Subscriber<CommandMsg>, ChannelError> {
        self.subscriber(&services::command(&self.fleet, robot), STREAM_HISTORY)
    }

    /// Publisher of the fleet status (control side).
    pub fn status_publisher(&self) -> Result<Publisher<StatusMsg>, ChannelError> {
        self.publisher(&services::status(&self.fleet), STATUS_HISTORY)
    }

    /// Subscriber of the fleet status (observers).
    pub fn status_subscriber(&self) -> Result<Subscriber<StatusMsg>, ChannelError> {
        self.subscriber(&services::status(&self.fleet), STATUS_HISTORY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_round_trip_through_shared_memory() {
        let fleet = format!("t{}", std::process::id());
        let a = Channels::open(&fleet, "hal-test").unwrap();
        let b = Channels::open(&fleet, "ctl-test").unwrap();
        let publisher = a.state_publisher("r1").unwrap();
        let subscriber = b.state_subscriber("r1").unwrap();
        assert_eq!(subscriber.newest().unwrap(), None);
        for seq in 0..10 {
            publisher.send(StateMsg { seq, x: seq as f64, ..Default::default() }).unwrap();
        }
        // The buffer keeps the newest; `newest` drains to the last one.
        let got = subscriber.newest().unwrap().unwrap();
        assert_eq!((got.seq, got.x), (9, 9.0));
        assert_eq!(subscriber.newest().unwrap(), None);
    }

    #[test]
    fn fleet_samples_round_trip_and_reject_another_fleet_size() {
        let fleet = format!("f{}", std::process::id());
        let a = Channels::open(&fleet, "hal-fleet-test").unwrap();
        let b = Channels::open(&fleet, "ctl-fleet-test").unwrap();
        let publisher = a.fleet_state_publisher(3).unwrap();
        let subscriber = b.fleet_state_subscriber(3).unwrap();
        assert!(subscriber.newest().unwrap().is_none());
        publisher.send_with(|i| StateMsg { seq: 1, x: i as f64, ..Default::default() }).unwrap();
        publisher.send_slice(&[StateMsg { seq: 2, ..Default::default() }; 3]).unwrap();
        let got = subscriber.newest().unwrap().unwrap();
        assert_eq!(got.payload().iter().map(|s| s.seq).collect::<Vec<_>>(), [2, 2, 2]);
        assert!(subscriber.newest().unwrap().is_none());
        // A process configured for 4 robots gets a clear error, not a misread slot.
        let wrong = b.fleet_state_subscriber(4).unwrap();
        publisher.send_with(|_| StateMsg::default()).unwrap();
        let err = wrong.newest().expect_err("size mismatch");
        assert!(matches!(err, ChannelError::FleetSize { expected: 4, got: 3, .. }), "{err}");
        // A copy of the wrong length is an error, not a panic, and publishes nothing.
        let _ = subscriber.newest().unwrap();
        let err = publisher.loan().unwrap().send_copy(&[StateMsg::default(); 2]).expect_err("2 entries for 3");
        assert!(err.to_string().contains("2 entries for a fleet sample of 3"), "{err}");
        assert!(subscriber.newest().unwrap().is_none());
    }
}
