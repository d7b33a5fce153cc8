//! Service naming, per-service QoS sized for the team, and the iceoryx2 configuration of a run.

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, SemanticString, ServiceName};

use crate::MAX_ROBOTS;
use crate::messages::{
    AgentStatus, BaseDecision, DesiredGraph, FaultAck, FaultReport, RecorderProgress, SharedMeasurement, VelocityCommand,
    WorldTick, WorldTruth,
};
use crate::validate::Validate;

/// Longest accepted run prefix.
pub const MAX_RUN_PREFIX_LEN: usize = 48;

/// Every publish/subscribe service of resmon; each has a paired event service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// [`WorldTick`]: process_sim -> everyone.
    WorldTick,
    /// [`WorldTruth`]: process_sim -> recorder/summary.
    WorldTruth,
    /// [`VelocityCommand`]: agents -> world.
    AgentCommand,
    /// [`SharedMeasurement`]: agents -> agents, one publish/subscribe service per sending robot
    /// (see [`Channel::per_sender`]).
    AgentMeasurement,
    /// [`AgentStatus`]: agents -> everyone.
    AgentStatus,
    /// [`FaultReport`]: agents -> base.
    FaultReport,
    /// [`FaultAck`]: base -> agents.
    FaultAck,
    /// [`DesiredGraph`]: base -> everyone.
    DesiredGraph,
    /// [`BaseDecision`]: base -> recorder, tools.
    BaseDecision,
    /// [`RecorderProgress`]: recorder -> world.
    RecorderProgress,
}

/// How many channels there are.
const CHANNELS: usize = 10;

impl Channel {
    /// All channels.
    pub const ALL: [Channel; CHANNELS] = [
        Channel::WorldTick,
        Channel::WorldTruth,
        Channel::AgentCommand,
        Channel::AgentMeasurement,
        Channel::AgentStatus,
        Channel::FaultReport,
        Channel::FaultAck,
        Channel::DesiredGraph,
        Channel::BaseDecision,
        Channel::RecorderProgress,
    ];

    /// Path below the run, e.g. `world/tick`.
    pub const fn path(self) -> &'static str {
        match self {
            Channel::WorldTick => "world/tick",
            Channel::WorldTruth => "world/truth",
            Channel::AgentCommand => "agent/command",
            Channel::AgentMeasurement => "agent/measurement",
            Channel::AgentStatus => "agent/status",
            Channel::FaultReport => "base/fault_report",
            Channel::FaultAck => "base/fault_ack",
            Channel::DesiredGraph => "base/desired_graph",
            Channel::BaseDecision => "base/decision",
            Channel::RecorderProgress => "recorder/progress",
        }
    }

    const fn index(self) -> usize {
        self as usize
    }

    /// Whether each sending robot has its own publish/subscribe service
    /// (`<channel path>/robot-<index>`), so that a receiver connects only to the senders it
    /// needs, and each receiving robot its own event service, its doorbell
    /// (`<channel path>/doorbell-<index>`), which only the senders it follows ring. A robot fuses the
    /// measurements of its few graph neighbours: with one service for the team, every agent was
    /// connected to every publisher, received every robot's measurement and each receive scanned
    /// all N connections (O(N²) per agent and tick, the largest item in a 64-robot profile).
    pub const fn per_sender(self) -> bool {
        matches!(self, Channel::AgentMeasurement)
    }
}

/// A wire message and the one channel that carries it.
pub trait Message:
    iceoryx2::prelude::ZeroCopySend + Validate + Copy + core::fmt::Debug + 'static
{
    /// The channel carrying this type.
    const CHANNEL: Channel;
}

macro_rules! message_channel {
    ($($ty:ident => $channel:ident),+ $(,)?) => {
        $(impl Message for $ty { const CHANNEL: Channel = Channel::$channel; })+
    };
}

/// A message of a [`Channel::per_sender`] channel: it names the robot whose service carries it.
pub trait PerSenderMessage: Message {
    /// The sending robot's index (0-based).
    fn sender(&self) -> u32;
}

impl PerSenderMessage for SharedMeasurement {
    fn sender(&self) -> u32 {
        self.robot
    }
}

message_channel!(
    WorldTick => WorldTick,
    WorldTruth => WorldTruth,
    VelocityCommand => AgentCommand,
    SharedMeasurement => AgentMeasurement,
    AgentStatus => AgentStatus,
    FaultReport => FaultReport,
    FaultAck => FaultAck,
    DesiredGraph => DesiredGraph,
    BaseDecision => BaseDecision,
    RecorderProgress => RecorderProgress,
);

/// A run prefix that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PrefixError {
    /// Empty prefix.
    #[error("run prefix is empty")]
    Empty,
    /// Too long.
    #[error(
        "run prefix {prefix:?} is {len} characters long; at most {MAX_RUN_PREFIX_LEN} are allowed"
    )]
    TooLong { prefix: String, len: usize },
    /// Contains a character outside `[A-Za-z0-9_-]`.
    #[error(
        "run prefix {prefix:?} contains {found:?}; only A-Z, a-z, 0-9, '_' and '-' are allowed"
    )]
    InvalidCharacter { prefix: String, found: char },
}

/// Checks that `prefix` is non-empty, at most [`MAX_RUN_PREFIX_LEN`] long and only `[A-Za-z0-9_-]`.
pub fn validate_run_prefix(prefix: &str) -> Result<(), PrefixError> {
    if prefix.is_empty() {
        return Err(PrefixError::Empty);
    }
    if let Some(found) = prefix
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(PrefixError::InvalidCharacter {
            prefix: prefix.to_string(),
            found,
        });
    }
    if prefix.len() > MAX_RUN_PREFIX_LEN {
        return Err(PrefixError::TooLong {
            prefix: prefix.to_string(),
            len: prefix.len(),
        });
    }
    Ok(())
}

/// The names of every service of one run: `resmon/<prefix>/<channel path>` for publish/subscribe
/// and the same plus `/event` for the paired event service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
    publish_subscribe: [ServiceName; CHANNELS],
    event: [ServiceName; CHANNELS],
    qos: QosProfile,
}

impl ServiceNames {
    /// Names for the run `run_prefix` (see [`validate_run_prefix`]).
    pub fn new(run_prefix: &str) -> Result<Self, PrefixError> {
        validate_run_prefix(run_prefix)?;
        let name = |suffix: &str, c: Channel| {
            let text = format!("resmon/{run_prefix}/{}{suffix}", c.path());
            // A validated prefix yields at most ~90 ASCII characters without reserved prefix,
            // well within iceoryx2's 255-character service names.
            ServiceName::new(&text).map_err(|_| PrefixError::TooLong {
                prefix: run_prefix.into(),
                len: text.len(),
            })
        };
        let mut publish_subscribe = Vec::with_capacity(CHANNELS);
        let mut event = Vec::with_capacity(CHANNELS);
        for c in Channel::ALL {
            publish_subscribe.push(name("", c)?);
            event.push(name("/event", c)?);
        }
        let into_array = |v: Vec<ServiceName>| -> [ServiceName; CHANNELS] {
            let mut it = v.into_iter();
            core::array::from_fn(|_| it.next().expect("exactly one name per channel"))
        };
        Ok(Self {
            prefix: run_prefix.to_string(),
            publish_subscribe: into_array(publish_subscribe),
            event: into_array(event),
            qos: QosProfile::Local,
        })
    }

    /// The same names with the QoS profile `qos` (every process of a run must use the same).
    pub fn with_qos(mut self, qos: QosProfile) -> Self {
        self.qos = qos;
        self
    }

    /// The QoS profile the run's services are opened with.
    pub fn qos_profile(&self) -> QosProfile {
        self.qos
    }

    /// Publish/subscribe QoS of `channel` under this run's profile.
    pub fn pubsub_qos(&self, channel: Channel, robot_count: u32) -> PubSubQos {
        match self.qos {
            QosProfile::Local => pubsub_qos(channel, robot_count),
            QosProfile::Bridged => bridged_pubsub_qos(robot_count),
        }
    }

    /// Event QoS of the service paired with `channel` under this run's profile.
    pub fn event_qos(&self, channel: Channel, robot_count: u32) -> EventQos {
        match self.qos {
            QosProfile::Local => event_qos(channel, robot_count),
            QosProfile::Bridged => bridged_event_qos(robot_count),
        }
    }

    /// QoS of a robot's doorbell (see `transport::Doorbell`) under this run's profile: any robot
    /// (and a restarted one) may ring it; its robot (and a restarted one, and tools) listen.
    pub fn doorbell_qos(&self, robot_count: u32) -> EventQos {
        match self.qos {
            QosProfile::Local => EventQos { max_listeners: FEW_PORTS, ..event_qos(Channel::AgentMeasurement, robot_count) },
            QosProfile::Bridged => bridged_event_qos(robot_count),
        }
    }

    /// The run prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Publish/subscribe service of `channel` (for a [`Channel::per_sender`] channel, the
    /// common stem of its senders' services, which is never opened itself).
    pub fn publish_subscribe(&self, channel: Channel) -> &ServiceName {
        &self.publish_subscribe[channel.index()]
    }

    /// Publish/subscribe service of robot index `robot` on a [`Channel::per_sender`] channel:
    /// `resmon/<prefix>/<channel path>/robot-<robot>`.
    pub fn sender_publish_subscribe(&self, channel: Channel, robot: usize) -> Result<ServiceName, PrefixError> {
        let text = format!("{}/robot-{robot}", self.publish_subscribe(channel).as_str());
        ServiceName::new(&text).map_err(|_| PrefixError::TooLong { prefix: self.prefix.clone(), len: text.len() })
    }

    /// Event service paired with `channel`.
    pub fn event(&self, channel: Channel) -> &ServiceName {
        &self.event[channel.index()]
    }

    /// The doorbell of robot index `robot` on a [`Channel::per_sender`] channel:
    /// `resmon/<prefix>/<channel path>/doorbell-<robot>`, an event service the robots it follows
    /// ring after publishing.
    pub fn doorbell(&self, channel: Channel, robot: usize) -> Result<ServiceName, PrefixError> {
        let text = format!("{}/doorbell-{robot}", self.publish_subscribe(channel).as_str());
        ServiceName::new(&text).map_err(|_| PrefixError::TooLong { prefix: self.prefix.clone(), len: text.len() })
    }

    /// Every event service a run's processes notify: the paired event of each channel that has
    /// one, and every robot's doorbell on the per-sender channels.
    pub fn notified_event_services(&self, robot_count: usize) -> Result<Vec<ServiceName>, PrefixError> {
        let mut out = Vec::new();
        for c in Channel::ALL {
            if c.per_sender() {
                for robot in 0..robot_count {
                    out.push(self.doorbell(c, robot)?);
                }
            } else {
                out.push(*self.event(c));
            }
        }
        Ok(out)
    }
}

/// How a run sizes its services.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum QosProfile {
    /// Every process on one iceoryx2 domain: each service sized for its own role
    /// ([`pubsub_qos`], [`event_qos`]), which keeps a 64-robot team's shared memory small.
    #[default]
    Local,
    /// The run spans domains bridged by iceoryx2's zenoh link tunnel: every service gets the same
    /// settings, [`bridged_pubsub_qos`] and [`bridged_event_qos`], which are also the defaults
    /// of the bridge's config ([`iceoryx2_bridge_config`]). A tunnel creates the mirror of a
    /// remote service with its config's defaults and opens a local one asking for them, and a
    /// resmon port asks for its profile's values: only equal settings let both succeed whoever
    /// comes first (with per-role sizes the tunnel's open failed with `OpenError::Ports`: "the
    /// service supports only 4 publishers but a support of 17 publishers was requested").
    Bridged,
}

impl QosProfile {
    /// Every profile, in the order of their names.
    pub const ALL: [QosProfile; 2] = [QosProfile::Local, QosProfile::Bridged];

    /// The name of the profile on command lines and in files.
    pub fn name(self) -> &'static str {
        match self {
            QosProfile::Local => "local",
            QosProfile::Bridged => "bridged",
        }
    }
}

impl std::fmt::Display for QosProfile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no [`QosProfile`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown QoS profile {0:?} (expected local or bridged)")]
pub struct UnknownQosProfile(pub String);

impl std::str::FromStr for QosProfile {
    type Err = UnknownQosProfile;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|q| q.name() == s).ok_or_else(|| UnknownQosProfile(s.into()))
    }
}

/// Queue depth of every connection in a bridged run: all samples of a many-to-one channel from
/// the robots of another domain reach a subscriber through ONE connection, the tunnel's mirror
/// publisher, so it must hold a tick of every robot's commands or statuses, twice over for a
/// reader that is one tick late.
pub fn bridged_backlog(robot_count: u32) -> usize {
    (2 * (robot_count as usize).clamp(1, MAX_ROBOTS)).max(FAULT_BACKLOG)
}

/// Publish/subscribe QoS of every service of a bridged run ([`QosProfile::Bridged`]): the
/// maximum over the channels of [`pubsub_qos`], and a [`bridged_backlog`]; but a history of 1
/// (not [`FAULT_REPORT_HISTORY`] or [`DECISION_HISTORY`]), since every channel has the same: across
/// hosts a recorder started after a decision was sent gets only the last one.
pub fn bridged_pubsub_qos(robot_count: u32) -> PubSubQos {
    let n = (robot_count as usize).clamp(1, MAX_ROBOTS);
    PubSubQos {
        max_publishers: n + EXTRA_PORTS,
        max_subscribers: n + EXTRA_PORTS,
        max_nodes: n + EXTRA_NODES,
        history_size: 1,
        subscriber_max_buffer_size: bridged_backlog(robot_count),
        subscriber_max_borrowed_samples: 2,
        enable_safe_overflow: true,
    }
}

/// Event QoS of every event service of a bridged run ([`QosProfile::Bridged`]).
pub fn bridged_event_qos(robot_count: u32) -> EventQos {
    let n = (robot_count as usize).clamp(1, MAX_ROBOTS);
    EventQos { max_notifiers: n + EXTRA_PORTS, max_listeners: n + EXTRA_PORTS, max_nodes: n + EXTRA_NODES, event_id_max_value: EVENT_ID_MAX_VALUE }
}

/// Publish/subscribe QoS of one service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubQos {
    /// Publishers that may exist at once.
    pub max_publishers: usize,
    /// Subscribers that may exist at once.
    pub max_subscribers: usize,
    /// Nodes (processes) that may open the service.
    pub max_nodes: usize,
    /// Samples a late subscriber receives on connecting.
    pub history_size: usize,
    /// Queue depth of each publisher→subscriber connection.
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold at once.
    pub subscriber_max_borrowed_samples: usize,
    /// Overwrite the oldest queued sample instead of blocking the publisher.
    pub enable_safe_overflow: bool,
}

/// Event QoS of one service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    /// Notifiers that may exist at once.
    pub max_notifiers: usize,
    /// Listeners that may exist at once.
    pub max_listeners: usize,
    /// Nodes (processes) that may open the service.
    pub max_nodes: usize,
    /// Largest event id a notifier may send.
    pub event_id_max_value: usize,
}

/// Every notification of the runtime carries the default event id 0 ("samples are waiting").
/// The listener's state is one counter per possible id and every wake-up drain swaps all of
/// them: with iceoryx2's default of 255 that was 256 atomic swaps per drain, most of an agent's
/// CPU time in a lockstep tick (profiled with perf).
pub const EVENT_ID_MAX_VALUE: usize = 0;

/// Nodes beyond the agents: sim, base, recorder, supervisor, the live view of `resmon run`, tools,
/// and restarted processes whose dead predecessors are not yet cleaned up.
const EXTRA_NODES: usize = 12;
/// Ports beyond one per robot on many-to-many services (base station, recorder, live view,
/// restarts, tools).
const EXTRA_PORTS: usize = 8;
/// Ports of a service with a single producer or consumer role (the process plus a restarted one,
/// plus tools).
const FEW_PORTS: usize = 4;
/// Subscribers of `AgentStatus`: world and base station (each possibly restarted) and tools.
const STATUS_READERS: usize = FEW_PORTS + 4;
/// Ticks queued per connection. iceoryx2 keeps one queue per publisher→subscriber connection
/// (`port/details/receiver.rs`: one ZeroCopyConnection per sender), so a lockstep tick from every
/// robot fits in any depth ≥ 1; the depth buys tolerance for a slow reader.
const TICK_BACKLOG: usize = 4;
/// In lockstep, how many ticks the world may run ahead of the recorder's [`RecorderProgress`].
/// The recorder then has at most this many ticks, and this many plus one of every agent's
/// per-tick messages, queued on any connection: within [`TICK_BACKLOG`], so none is overwritten.
pub const RECORDER_LAG_TICKS: u64 = 2;
const _: () = assert!(RECORDER_LAG_TICKS >= 2 && RECORDER_LAG_TICKS as usize + 1 < TICK_BACKLOG);
/// Fault reports/acks are rare and retried; a deeper queue absorbs bursts.
const FAULT_BACKLOG: usize = 16;
/// Reports a restarted base station gets from each agent's publisher when it connects: those
/// its predecessor received but did not live to journal would otherwise wait for the agent's
/// retry, `REPORT_RETRY_TICKS` lockstep ticks that each run into the deadline, since the
/// station decides a tick only with a report for every sensor the statuses believe failed.
/// Reports already journaled come again as duplicates, which the station acknowledges once more.
pub const FAULT_REPORT_HISTORY: usize = 4;
const _: () = assert!(FAULT_REPORT_HISTORY <= FAULT_BACKLOG);
/// Decisions a recorder (or tool) gets when it connects after the base station sent them: a run
/// has a few (the paper run nine), and a recorder started late must not lose them.
pub const DECISION_HISTORY: usize = 8;
const _: () = assert!(DECISION_HISTORY < FAULT_BACKLOG);

/// QoS of `channel` for a team of `robot_count` robots (clamped to 1..=MAX_ROBOTS).
/// Every process of a run must use the same `robot_count`: on open, the values are minimum
/// requirements on the existing service.
pub fn pubsub_qos(channel: Channel, robot_count: u32) -> PubSubQos {
    let n = (robot_count as usize).clamp(1, MAX_ROBOTS);
    let many = n + EXTRA_PORTS;
    let (max_publishers, max_subscribers, history_size, buffer) = match channel {
        // A restarted agent gets the tick in progress at once (the world waits for its answer).
        Channel::WorldTick => (FEW_PORTS, many, 1, TICK_BACKLOG),
        Channel::WorldTruth => (FEW_PORTS, FEW_PORTS, 0, TICK_BACKLOG),
        Channel::AgentCommand => (many, many, 0, TICK_BACKLOG),
        // ... and each neighbour's latest measurement, which it needs for that tick. One service
        // per sending robot: its publisher (plus a restarted one and tools), every robot that may
        // become its neighbour, and tools.
        Channel::AgentMeasurement => (FEW_PORTS, many, 1, TICK_BACKLOG),
        // Read by the world, the base station and tools (recorder, live view, chaos monitor),
        // never by agents: sized for those, since every agent's publisher reserves memory for
        // each possible subscriber. A restarted base station gets every robot's latest status
        // at once: it needs the statuses of the tick in progress, sent before it was up.
        Channel::AgentStatus => (many, STATUS_READERS, 1, TICK_BACKLOG),
        Channel::FaultReport => (many, many, FAULT_REPORT_HISTORY, FAULT_BACKLOG),
        Channel::FaultAck => (FEW_PORTS, many, 0, FAULT_BACKLOG),
        // A (re)starting process gets the graph in force at once.
        Channel::DesiredGraph => (FEW_PORTS, many, 1, TICK_BACKLOG),
        // Read by the recorder and tools only.
        Channel::BaseDecision => (FEW_PORTS, FEW_PORTS, DECISION_HISTORY, FAULT_BACKLOG),
        // The world (and a restarted one, and tools) gets the recorder's hello when it connects.
        Channel::RecorderProgress => (FEW_PORTS, FEW_PORTS, 1, TICK_BACKLOG),
    };
    PubSubQos {
        max_publishers,
        max_subscribers,
        max_nodes: n + EXTRA_NODES,
        history_size,
        subscriber_max_buffer_size: buffer,
        subscriber_max_borrowed_samples: 2,
        enable_safe_overflow: true,
    }
}

/// QoS of the event service paired with `channel`: one notifier per publisher, one listener per
/// subscriber. On a [`Channel::per_sender`] channel every robot may notify (its doorbells).
pub fn event_qos(channel: Channel, robot_count: u32) -> EventQos {
    let q = pubsub_qos(channel, robot_count);
    let senders = if channel.per_sender() { (robot_count as usize).clamp(1, MAX_ROBOTS) + EXTRA_PORTS } else { q.max_publishers };
    EventQos {
        max_notifiers: senders,
        max_listeners: q.max_subscribers,
        max_nodes: q.max_nodes,
        event_id_max_value: EVENT_ID_MAX_VALUE,
    }
}

/// The iceoryx2 file-name prefix of a run: `rsm.<prefix>.`. The terminating '.' cannot occur in
/// a run prefix or a node id, so no run's file names are a prefix-extension of another's
/// (with a bare `<prefix>`, run `a1`'s node `234` would look like run `a`'s node `1234`).
pub fn iceoryx2_file_prefix(run_prefix: &str) -> Result<String, PrefixError> {
    validate_run_prefix(run_prefix)?;
    Ok(format!("rsm.{run_prefix}."))
}

/// A team size outside 1..=MAX_ROBOTS.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// Invalid prefix.
    #[error(transparent)]
    Prefix(#[from] PrefixError),
    /// Invalid team size.
    #[error("robot_count = {0} must be in 1..={MAX_ROBOTS}")]
    RobotCount(u32),
    /// iceoryx2 refused the file-name prefix.
    #[error("iceoryx2 refuses {0:?} as global.prefix")]
    FilePrefix(String),
}

/// The iceoryx2 configuration of a run: `global.prefix` isolates it (two configs with different
/// run prefixes never see each other's nodes or services) and the default QoS fits the team.
/// All processes of a run must use the same config.
pub fn iceoryx2_config(run_prefix: &str, robot_count: u32) -> Result<Config, ConfigError> {
    if robot_count == 0 || robot_count as usize > MAX_ROBOTS {
        return Err(ConfigError::RobotCount(robot_count));
    }
    let file_prefix = iceoryx2_file_prefix(run_prefix)?;
    let mut config = Config::default();
    config.global.prefix = FileName::new(file_prefix.as_bytes())
        .map_err(|_| ConfigError::FilePrefix(file_prefix.clone()))?;
    let n = robot_count as usize;
    let ps = &mut config.defaults.publish_subscribe;
    ps.max_publishers = n + EXTRA_PORTS;
    ps.max_subscribers = n + EXTRA_PORTS;
    ps.max_nodes = n + EXTRA_NODES;
    ps.subscriber_max_buffer_size = TICK_BACKLOG;
    ps.enable_safe_overflow = true;
    let ev = &mut config.defaults.event;
    ev.max_notifiers = n + EXTRA_PORTS;
    ev.max_listeners = n + EXTRA_PORTS;
    ev.max_nodes = n + EXTRA_NODES;
    Ok(config)
}

/// The iceoryx2 configuration of a bridge in one domain of a run (iceoryx2's zenoh link tunnel,
/// which loads it from `./config/iceoryx2.toml`): the domain's [`iceoryx2_config`] whose
/// defaults are the settings of every service of a bridged run ([`QosProfile::Bridged`]), since
/// the bridge creates and opens services with its defaults. Only the bridge gets these defaults:
/// with raised defaults in every process of a local run (they should apply to nothing, every
/// resmon service sets its QoS) the 64-robot loop ran at 63 and 70 ticks/s instead of 94 and 102
/// (two short runs each); the cause is not found yet.
pub fn iceoryx2_bridge_config(domain: &str, robot_count: u32) -> Result<Config, ConfigError> {
    let mut config = iceoryx2_config(domain, robot_count)?;
    let q = bridged_pubsub_qos(robot_count);
    let ps = &mut config.defaults.publish_subscribe;
    ps.max_publishers = q.max_publishers;
    ps.max_subscribers = q.max_subscribers;
    ps.max_nodes = q.max_nodes;
    ps.publisher_history_size = q.history_size;
    ps.subscriber_max_buffer_size = q.subscriber_max_buffer_size;
    ps.subscriber_max_borrowed_samples = q.subscriber_max_borrowed_samples;
    ps.enable_safe_overflow = q.enable_safe_overflow;
    let e = bridged_event_qos(robot_count);
    let ev = &mut config.defaults.event;
    ev.max_notifiers = e.max_notifiers;
    ev.max_listeners = e.max_listeners;
    ev.max_nodes = e.max_nodes;
    ev.event_id_max_value = e.event_id_max_value;
    // resmon's event services set none of these, so they take iceoryx2's defaults on both sides.
    ev.deadline = None;
    ev.notifier_created_event = None;
    ev.notifier_dropped_event = None;
    ev.notifier_dead_event = None;
    Ok(config)
}
