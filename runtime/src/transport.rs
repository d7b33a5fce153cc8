//! The typed transport: [`Outbox`] (publisher + notifier) and [`Inbox`] (subscriber + listener)
//! over iceoryx2 `ipc::Service`; for [`Channel::per_sender`] channels [`SenderInboxes`]
//! (subscribers to the robots followed) and [`Doorbell`] (the listener they ring); node creation
//! and stale-resource cleanup.

use core::cell::RefCell;
use core::fmt::Debug;
use std::ops::ControlFlow;
use std::collections::BTreeMap;
use std::error::Error as StdError;

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{
    event as event_factory, publish_subscribe as pubsub_factory,
};

use ipc_types::PROTOCOL_VERSION;
use team_model::graph::all_robots;
use ipc_types::services::{
    Channel, EventQos, Message, PerSenderMessage, PubSubQos, ServiceNames,
};
use ipc_types::validate::{InvalidMessage, ValidationContext};

/// An iceoryx2 failure, with the service and operation it happened in.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The node name is not a valid iceoryx2 node name.
    #[error("invalid node name {name:?}: {reason}")]
    NodeName { name: String, reason: String },
    /// The node could not be created.
    #[error("cannot create iceoryx2 node {name:?}: {source}")]
    NodeCreation {
        name: String,
        #[source]
        source: iceoryx2::node::NodeCreationFailure,
    },
    /// Listing the nodes of the run failed.
    #[error("cannot list the iceoryx2 nodes of the run: {0}")]
    NodeList(#[source] iceoryx2::node::NodeListFailure),
    /// The service exists with another payload type.
    #[error(
        "service `{service}`: peer binary speaks another protocol version \
         (this binary uses payload {type_name}, protocol v{PROTOCOL_VERSION}; the existing service has another type or layout)"
    )]
    IncompatibleTypes { service: String, type_name: String },
    /// The service exists with smaller capacities or another overflow policy.
    #[error(
        "service `{service}` was created with other capacities ({detail:?}); \
         all processes of a run must be started with the same robot_count"
    )]
    IncompatibleQos { service: String, detail: String },
    /// Any other iceoryx2 failure.
    #[error("{operation} on service `{service}` failed: {source}")]
    Service {
        service: String,
        operation: &'static str,
        #[source]
        source: Box<dyn StdError + Send + Sync>,
    },
    /// A [`Channel::per_sender`] channel was opened without naming the sending robot.
    #[error(
        "channel `{channel}` has one service per sending robot: publish with \
         Outbox::create_for_robot and receive with SenderInboxes"
    )]
    SenderRequired { channel: &'static str },
    /// [`Outbox::send`] refused a message that would be rejected by every receiver.
    #[error("refusing to send an invalid {type_name} on `{service}`: {source}")]
    InvalidOutgoing {
        service: String,
        type_name: &'static str,
        #[source]
        source: InvalidMessage,
    },
}

impl IpcError {
    fn service<E: StdError + Send + Sync + 'static>(
        service: &ServiceName,
        operation: &'static str,
    ) -> impl FnOnce(E) -> IpcError {
        let service = service.as_str().to_string();
        move |e| IpcError::Service {
            service,
            operation,
            source: Box::new(e),
        }
    }
}

/// The publish/subscribe port factory of payload `P`.
pub type PubSubService<P> = pubsub_factory::PortFactory<ipc::Service, P, ()>;
/// The event port factory.
pub type EventService = event_factory::PortFactory<ipc::Service>;

/// Something a `Waiter` (crate::wait) watches: a listener whose wake-ups it consumes when the WaitSet
/// reports them. Implemented by [`Inbox`] and by a bare iceoryx2 `Listener`.
pub trait WakeupSource {
    /// The listener to attach.
    fn listener(&self) -> &Listener<ipc::Service>;
    /// Consumes the listener's pending wake-ups (called only when the WaitSet reported it).
    fn consume_wakeups(&self);
}

impl WakeupSource for Listener<ipc::Service> {
    fn listener(&self) -> &Listener<ipc::Service> {
        self
    }

    fn consume_wakeups(&self) {
        // A failed try_wait leaves the wake-up pending: the WaitSet reports it again.
        let _ = self.try_wait(|_| {});
    }
}

/// Creates the node of one process with the run's config (see [`ipc_types::iceoryx2_config`]).
pub fn create_node(config: &Config, name: &str) -> Result<Node<ipc::Service>, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| IpcError::NodeName {
        name: name.to_string(),
        reason: format!("{e:?}"),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .create::<ipc::Service>()
        .map_err(|source| IpcError::NodeCreation {
            name: name.to_string(),
            source,
        })
}

/// What [`cleanup_stale_resources`] found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Nodes whose process is alive.
    pub alive: usize,
    /// Dead nodes found.
    pub dead: usize,
    /// Dead nodes whose resources are gone now (removed here or by another process).
    pub removed: usize,
    /// Dead nodes that could not be cleaned up, with the reason.
    pub failed: Vec<String>,
    /// Nodes in an inaccessible or undefined state (other user, corrupted files).
    pub unknown: usize,
}

/// Removes the resources of every dead node of the run `config` (used by the supervisor before
/// start). Nodes of other runs (other `global.prefix`) are not touched.
pub fn cleanup_stale_resources(config: &Config) -> Result<CleanupReport, IpcError> {
    let mut report = CleanupReport::default();
    Node::<ipc::Service>::list(config, |state| {
        match state {
            NodeState::Alive(_) => report.alive += 1,
            NodeState::Dead(view) => {
                report.dead += 1;
                let id = format!("{:?}", view.id());
                match view.try_remove_stale_resources() {
                    Ok(()) | Err(iceoryx2::node::NodeCleanupFailure::ResourcesAlreadyCleanedUp) => {
                        report.removed += 1
                    }
                    Err(e) => report.failed.push(format!("node {id}: {e}")),
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => report.unknown += 1,
        }
        CallbackProgression::Continue
    })
    .map_err(IpcError::NodeList)?;
    Ok(report)
}

fn is_qos_mismatch(e: PublishSubscribeOpenError) -> bool {
    use PublishSubscribeOpenError as E;
    matches!(
        e,
        E::DoesNotSupportRequestedMinBufferSize
            | E::DoesNotSupportRequestedMinHistorySize
            | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | E::DoesNotSupportRequestedAmountOfPublishers
            | E::DoesNotSupportRequestedAmountOfSubscribers
            | E::DoesNotSupportRequestedAmountOfNodes
            | E::IncompatibleOverflowBehavior
    )
}

/// Opens or creates the publish/subscribe service `name` with payload `P` and `qos`.
/// A payload type mismatch is reported as [`IpcError::IncompatibleTypes`].
pub fn open_publish_subscribe<P: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    qos: &PubSubQos,
) -> Result<PubSubService<P>, IpcError> {
    node.service_builder(name)
        .publish_subscribe::<P>()
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(qos.max_nodes)
        .history_size(qos.history_size)
        .subscriber_max_buffer_size(qos.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(qos.subscriber_max_borrowed_samples)
        .enable_safe_overflow(qos.enable_safe_overflow)
        .open_or_create()
        .map_err(|e| {
            use PublishSubscribeOpenOrCreateError as OC;
            let service = name.as_str().to_string();
            match e {
                OC::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes
                    | PublishSubscribeOpenError::IncompatibleMessagingPattern,
                ) => IpcError::IncompatibleTypes {
                    service,
                    // Type names are trusted: they come from our own derives.
                    type_name: unsafe { <P as ZeroCopySend>::type_name() }.to_string(),
                },
                OC::PublishSubscribeOpenError(o) if is_qos_mismatch(o) => {
                    IpcError::IncompatibleQos {
                        service,
                        detail: format!("{o:?}"),
                    }
                }
                other => IpcError::service(name, "open_or_create publish_subscribe")(other),
            }
        })
}

/// Opens or creates the event service `name` with `qos`.
pub fn open_event(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    qos: &EventQos,
) -> Result<EventService, IpcError> {
    node.service_builder(name)
        .event()
        .max_notifiers(qos.max_notifiers)
        .max_listeners(qos.max_listeners)
        .max_nodes(qos.max_nodes)
        .event_id_max_value(qos.event_id_max_value)
        .open_or_create()
        .map_err(|e| {
            use EventOpenError as O;
            let service = name.as_str().to_string();
            match e {
                EventOpenOrCreateError::EventOpenError(
                    o @ (O::DoesNotSupportRequestedAmountOfNotifiers
                    | O::DoesNotSupportRequestedAmountOfListeners
                    | O::DoesNotSupportRequestedAmountOfNodes
                    | O::DoesNotSupportRequestedMaxEventId),
                ) => IpcError::IncompatibleQos {
                    service,
                    detail: format!("{o:?}"),
                },
                EventOpenOrCreateError::EventOpenError(O::IncompatibleMessagingPattern) => {
                    IpcError::IncompatibleTypes {
                        service,
                        type_name: "event".into(),
                    }
                }
                other => IpcError::service(name, "open_or_create event")(other),
            }
        })
}

/// How an [`Outbox`] wakes its receivers.
enum Wake {
    /// The channel's event service: every listener (boxed: a notifier is large).
    Channel(Box<(EventService, Notifier<ipc::Service>)>),
    /// A [`Channel::per_sender`] channel: the doorbells of the robots chosen with
    /// [`Outbox::set_doorbells`] (robot -> its doorbell service and our notifier on it).
    Doorbells(Box<Doorbells>),
}

/// The doorbells an [`Outbox`] of a per-sender channel rings.
struct Doorbells {
    names: ServiceNames,
    qos: EventQos,
    /// Robot -> its doorbell service and our notifier on it.
    rings: BTreeMap<usize, (EventService, Notifier<ipc::Service>)>,
}

/// Sending side of a channel: validates, publishes and wakes the listeners.
pub struct Outbox<T: Message> {
    name: ServiceName,
    ctx: ValidationContext,
    service: PubSubService<T>,
    publisher: Publisher<ipc::Service, T, ()>,
    wake: Wake,
    subscribers_seen: usize,
    sent: u64,
}

impl<T: Message> Debug for Outbox<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Outbox")
            .field("service", &self.name.as_str())
            .field("sent", &self.sent)
            .finish()
    }
}

impl<T: Message> Outbox<T> {
    /// Opens (or creates) `T`'s channel of the run and creates the publisher and notifier.
    /// `ctx` sizes the QoS (robot_count) and validates outgoing messages.
    pub fn create(
        node: &Node<ipc::Service>,
        names: &ServiceNames,
        ctx: &ValidationContext,
    ) -> Result<Self, IpcError> {
        Self::create_with(node, names, ctx, None)
    }

    /// Like [`Self::create`], for robot index `robot`: on a [`Channel::per_sender`] channel it
    /// publishes on the robot's own service and rings the doorbells chosen with
    /// [`Self::set_doorbells`] (none at first); on any other channel it is [`Self::create`].
    pub fn create_for_robot(
        node: &Node<ipc::Service>,
        names: &ServiceNames,
        ctx: &ValidationContext,
        robot: usize,
    ) -> Result<Self, IpcError> {
        Self::create_with(node, names, ctx, Some(robot))
    }

    fn create_with(
        node: &Node<ipc::Service>,
        names: &ServiceNames,
        ctx: &ValidationContext,
        robot: Option<usize>,
    ) -> Result<Self, IpcError> {
        let name = data_service_name(names, T::CHANNEL, robot)?;
        let service =
            open_publish_subscribe::<T>(node, &name, &names.pubsub_qos(T::CHANNEL, ctx.robot_count()))?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(IpcError::service(&name, "create publisher"))?;
        let wake = if T::CHANNEL.per_sender() {
            Wake::Doorbells(Box::new(Doorbells { names: names.clone(), qos: names.doorbell_qos(ctx.robot_count()), rings: BTreeMap::new() }))
        } else {
            let event_name = *names.event(T::CHANNEL);
            let event = open_event(node, &event_name, &names.event_qos(T::CHANNEL, ctx.robot_count()))?;
            let notifier = event
                .notifier_builder()
                .create()
                .map_err(IpcError::service(&event_name, "create notifier"))?;
            Wake::Channel(Box::new((event, notifier)))
        };
        let subscribers_seen = service.dynamic_config().number_of_subscribers();
        Ok(Self {
            name,
            ctx: *ctx,
            service,
            publisher,
            wake,
            subscribers_seen,
            sent: 0,
        })
    }

    /// On a [`Channel::per_sender`] channel: rings exactly the doorbells of the robots in
    /// `robots` (bit i = robot index i, robots of the team only) from now on, opening those not
    /// rung yet and closing the others; an agent rings its graph neighbours, the robots that
    /// follow it. Returns whether the set changed; on a failure the doorbells opened so far stay,
    /// and a later call retries the rest. On any other channel it does nothing.
    pub fn set_doorbells(&mut self, node: &Node<ipc::Service>, robots: u128) -> Result<bool, IpcError> {
        let Wake::Doorbells(doorbells) = &mut self.wake else {
            return Ok(false);
        };
        let Doorbells { names, qos, rings } = doorbells.as_mut();
        let wanted = robots & all_robots(self.ctx.robot_count() as usize);
        if wanted == rings.keys().fold(0u128, |m, &i| m | 1u128 << i) {
            return Ok(false);
        }
        rings.retain(|&i, _| wanted & (1u128 << i) != 0);
        for i in (0..128).filter(|&i| wanted & (1u128 << i) != 0) {
            if rings.contains_key(&i) {
                continue;
            }
            let name = doorbell_name(names, T::CHANNEL, i)?;
            let event = open_event(node, &name, qos)?;
            let notifier = event.notifier_builder().create().map_err(IpcError::service(&name, "create notifier"))?;
            rings.insert(i, (event, notifier));
        }
        Ok(true)
    }

    /// Validates `msg`, publishes a copy and notifies the listeners. Returns the number of
    /// subscribers the sample reached.
    pub fn send(&mut self, msg: &T) -> Result<usize, IpcError> {
        let reached = self.publish(msg)?;
        self.notify()?;
        Ok(reached)
    }

    /// Like [`Self::send`], but on a [`Channel::per_sender`] channel rings only the doorbells of
    /// the robots in `robots` (bit i = robot index i) among those set with
    /// [`Self::set_doorbells`]; on any other channel it wakes every listener. The sample reaches
    /// every subscriber all the same: a robot not woken finds it at its next look. With every
    /// measurement waking every robot a tick cost O(N²) wake-ups, and with one event service
    /// for all robots every send walked all N listeners; a robot only needs its neighbours.
    pub fn send_to(&mut self, msg: &T, robots: u128) -> Result<usize, IpcError> {
        let reached = self.publish(msg)?;
        self.ring(robots)?;
        Ok(reached)
    }

    /// Like [`Self::send`], but wakes no one: for news a reader needs only at its next look,
    /// which a wake-up would cost it a syscall and a context switch for (the recorder's progress
    /// while it keeps up).
    pub fn send_without_waking(&mut self, msg: &T) -> Result<usize, IpcError> {
        self.publish(msg)
    }

    fn publish(&mut self, msg: &T) -> Result<usize, IpcError> {
        msg.validate(&self.ctx)
            .map_err(|source| IpcError::InvalidOutgoing {
                service: self.name.as_str().to_string(),
                type_name: unsafe { <T as ZeroCopySend>::type_name() },
                source,
            })?;
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(IpcError::service(&self.name, "loan sample"))?;
        sample.payload_mut().write(*msg);
        // SAFETY: the payload was fully written on the line above.
        let sample = unsafe { sample.assume_init() };
        let reached = sample
            .send()
            .map_err(IpcError::service(&self.name, "send sample"))?;
        self.sent += 1;
        Ok(reached)
    }

    fn notify(&self) -> Result<(), IpcError> {
        self.ring(u128::MAX)
    }

    /// Wakes the channel's listeners, or the doorbells in `robots` of a per-sender channel.
    fn ring(&self, robots: u128) -> Result<(), IpcError> {
        match &self.wake {
            Wake::Channel(channel) => channel.1.notify().map(|_| ()).map_err(IpcError::service(&self.name, "notify")),
            Wake::Doorbells(doorbells) => {
                for (_, (_, notifier)) in doorbells.rings.iter().filter(|&(&i, _)| robots & (1u128 << i) != 0) {
                    notifier.notify().map_err(IpcError::service(&self.name, "ring a doorbell"))?;
                }
                Ok(())
            }
        }
    }

    /// Connects subscribers that appeared since the last send, which delivers the history
    /// (DesiredGraph) to late joiners, and notifies them if the number of subscribers grew. Call
    /// it periodically on services with history; returns whether that number grew. (A subscriber
    /// that replaced a dead one, e.g. a restarted base station's, gets the history but no
    /// notification: it finds the samples on its next look, at most a wait slice later.)
    pub fn update_connections(&mut self) -> Result<bool, IpcError> {
        self.publisher
            .update_connections()
            .map_err(IpcError::service(&self.name, "update connections"))?;
        let now = self.service.dynamic_config().number_of_subscribers();
        let grew = now > self.subscribers_seen;
        self.subscribers_seen = now;
        if grew {
            self.notify()?;
        }
        Ok(grew)
    }

    /// Messages sent successfully.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// The publish/subscribe service name.
    pub fn service_name(&self) -> &ServiceName {
        &self.name
    }
}

/// Counters of an [`Inbox`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InboxStats {
    /// Samples taken from the subscriber.
    pub received: u64,
    /// Samples that passed validation and were handed to the callback.
    pub delivered: u64,
    /// Samples dropped because validation failed.
    pub invalid: u64,
    /// Failed `receive` calls (e.g. connection to a dead publisher); draining stops at one.
    pub receive_errors: u64,
    /// Last validation failure.
    pub last_invalid: Option<InvalidMessage>,
    /// Last receive failure.
    pub last_receive_error: Option<String>,
}

impl InboxStats {
    fn add(&mut self, round: InboxStats) {
        self.received += round.received;
        self.delivered += round.delivered;
        self.invalid += round.invalid;
        self.receive_errors += round.receive_errors;
        if round.last_invalid.is_some() {
            self.last_invalid = round.last_invalid;
        }
        if round.last_receive_error.is_some() {
            self.last_receive_error = round.last_receive_error;
        }
    }
}

/// Receiving side of a channel: validates every sample and drops invalid ones.
pub struct Inbox<T: Message> {
    name: ServiceName,
    _service: PubSubService<T>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    _event: EventService,
    listener: Listener<ipc::Service>,
    max_per_drain: usize,
    stats: RefCell<InboxStats>,
}

impl<T: Message> Debug for Inbox<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Inbox")
            .field("service", &self.name.as_str())
            .field("stats", &self.stats)
            .finish()
    }
}

impl<T: Message> Inbox<T> {
    /// Opens (or creates) `T`'s channel of the run and creates the subscriber and listener.
    /// `ctx` sizes the QoS (robot_count).
    pub fn create(
        node: &Node<ipc::Service>,
        names: &ServiceNames,
        ctx: &ValidationContext,
    ) -> Result<Self, IpcError> {
        Self::create_with(node, names, ctx)
    }

    fn create_with(
        node: &Node<ipc::Service>,
        names: &ServiceNames,
        ctx: &ValidationContext,
    ) -> Result<Self, IpcError> {
        let name = data_service_name(names, T::CHANNEL, None)?;
        let qos = names.pubsub_qos(T::CHANNEL, ctx.robot_count());
        let service = open_publish_subscribe::<T>(node, &name, &qos)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(IpcError::service(&name, "create subscriber"))?;
        let event_name = *names.event(T::CHANNEL);
        let event = open_event(node, &event_name, &names.event_qos(T::CHANNEL, ctx.robot_count()))?;
        let listener = event.listener_builder().create().map_err(IpcError::service(&event_name, "create listener"))?;
        let max_per_drain = max_per_drain(&qos);
        Ok(Self {
            name,
            _service: service,
            subscriber,
            _event: event,
            listener,
            max_per_drain,
            stats: RefCell::new(InboxStats::default()),
        })
    }

    /// The listener to attach to a WaitSet (through `Waiter` (crate::wait), which consumes
    /// its wake-ups).
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Receives every pending sample (at most what all queues can hold), validates it against
    /// `ctx` and calls `on_message` with each valid one. Invalid samples and receive failures are
    /// counted in [`Self::stats`]. Returns the number delivered. Wake-ups are not touched (no
    /// syscall): the `Waiter` (crate::wait) consumes them, and an unconsumed one only makes
    /// later notifications free. Takes `&self` so it can be called while [`Self::listener`] is
    /// attached to a WaitSet.
    pub fn drain<F: FnMut(&T)>(&self, ctx: &ValidationContext, mut on_message: F) -> usize {
        let mut round = InboxStats::default();
        drain_subscriber(&self.subscriber, self.max_per_drain, &mut round, |msg: &T| msg.validate(ctx), &mut |msg: &T| {
            on_message(msg);
            ControlFlow::Continue(())
        });
        let delivered = round.delivered as usize;
        self.stats.borrow_mut().add(round);
        delivered
    }

    /// Whether samples are queued (e.g. after a [`Self::drain`] that hit its per-call limit
    /// while publishers kept sending).
    pub fn has_pending(&self) -> Result<bool, IpcError> {
        self.subscriber
            .has_samples()
            .map_err(IpcError::service(&self.name, "has_samples"))
    }

    /// Counters since creation (a copy).
    pub fn stats(&self) -> InboxStats {
        self.stats.borrow().clone()
    }

    /// The publish/subscribe service name.
    pub fn service_name(&self) -> &ServiceName {
        &self.name
    }
}

impl<T: Message> WakeupSource for Inbox<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    fn consume_wakeups(&self) {
        consume_listener_wakeups(&self.listener, &self.stats);
    }
}

/// A failed try_wait leaves the wake-up pending (the WaitSet reports it again); it is counted.
fn consume_listener_wakeups(listener: &Listener<ipc::Service>, stats: &RefCell<InboxStats>) {
    if let Err(e) = listener.try_wait(|_| {}) {
        let mut stats = stats.borrow_mut();
        stats.receive_errors += 1;
        stats.last_receive_error = Some(format!("listener try_wait: {e:?}"));
    }
}

/// The publish/subscribe service carrying `channel` (from robot `sender`, on a
/// [`Channel::per_sender`] channel, where naming the sender is required).
fn data_service_name(names: &ServiceNames, channel: Channel, sender: Option<usize>) -> Result<ServiceName, IpcError> {
    match (channel.per_sender(), sender) {
        (false, _) => Ok(*names.publish_subscribe(channel)),
        (true, Some(robot)) => names.sender_publish_subscribe(channel, robot).map_err(|e| IpcError::Service {
            service: names.publish_subscribe(channel).as_str().to_string(),
            operation: "name the sender's service",
            source: Box::new(e),
        }),
        (true, None) => Err(IpcError::SenderRequired { channel: channel.path() }),
    }
}

fn doorbell_name(names: &ServiceNames, channel: Channel, robot: usize) -> Result<ServiceName, IpcError> {
    names.doorbell(channel, robot).map_err(|e| IpcError::Service { service: format!("{}/doorbell-{robot}", names.publish_subscribe(channel).as_str()), operation: "name a doorbell", source: Box::new(e) })
}

/// Robot `robot`'s doorbell on the [`Channel::per_sender`] channel of `T`: the listener a
/// `Waiter` (crate::wait) waits on for the samples of the robots it follows
/// ([`SenderInboxes`]), rung by their [`Outbox::send_to`].
pub struct Doorbell {
    _event: EventService,
    listener: Listener<ipc::Service>,
    stats: RefCell<InboxStats>,
}

impl Debug for Doorbell {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Doorbell").finish_non_exhaustive()
    }
}

impl Doorbell {
    /// Opens (or creates) the doorbell of robot index `robot` on `T`'s channel, which must be
    /// [`Channel::per_sender`].
    pub fn create<T: PerSenderMessage>(node: &Node<ipc::Service>, names: &ServiceNames, ctx: &ValidationContext, robot: usize) -> Result<Self, IpcError> {
        let name = doorbell_name(names, T::CHANNEL, robot)?;
        let event = open_event(node, &name, &names.doorbell_qos(ctx.robot_count()))?;
        let listener = event.listener_builder().create().map_err(IpcError::service(&name, "create listener"))?;
        Ok(Self { _event: event, listener, stats: RefCell::new(InboxStats::default()) })
    }

    /// Failed wake-up consumptions (counted like an inbox's receive errors).
    pub fn stats(&self) -> InboxStats {
        self.stats.borrow().clone()
    }
}

impl WakeupSource for Doorbell {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    fn consume_wakeups(&self) {
        consume_listener_wakeups(&self.listener, &self.stats);
    }
}

/// Everything one subscriber can have queued at once: every publisher's full queue.
fn max_per_drain(qos: &PubSubQos) -> usize {
    qos.max_publishers * qos.subscriber_max_buffer_size + qos.history_size
}

/// Receives up to `max` samples from `subscriber`, hands those `accept` passes to `on_message`
/// and counts everything in `round`. Stops at the first receive failure, and after a sample for
/// which `on_message` breaks.
fn drain_subscriber<T: Message>(
    subscriber: &Subscriber<ipc::Service, T, ()>,
    max: usize,
    round: &mut InboxStats,
    accept: impl Fn(&T) -> Result<(), InvalidMessage>,
    on_message: &mut impl FnMut(&T) -> ControlFlow<()>,
) {
    for _ in 0..max {
        match subscriber.receive() {
            Ok(Some(sample)) => {
                round.received += 1;
                let msg: &T = sample.payload();
                match accept(msg) {
                    Ok(()) => {
                        round.delivered += 1;
                        if on_message(msg).is_break() {
                            break;
                        }
                    }
                    Err(e) => {
                        round.invalid += 1;
                        round.last_invalid = Some(e);
                    }
                }
            }
            Ok(None) => break,
            Err(e) => {
                round.receive_errors += 1;
                round.last_receive_error = Some(format!("receive: {e:?}"));
                break;
            }
        }
    }
}

/// Receiving side of a [`Channel::per_sender`] channel: one subscriber on the service of each
/// robot it [`follows`](Self::follow). A robot follows its graph neighbours, so it is connected
/// to, and receives from, only those; they ring its [`Doorbell`].
pub struct SenderInboxes<T: PerSenderMessage> {
    names: ServiceNames,
    qos: PubSubQos,
    robot_count: u32,
    /// Followed robot -> its service and our subscriber on it.
    followed: RefCell<BTreeMap<usize, Followed<T>>>,
    stats: RefCell<InboxStats>,
}

/// A followed robot's service and the subscriber on it.
type Followed<T> = (PubSubService<T>, Subscriber<ipc::Service, T, ()>);

impl<T: PerSenderMessage> Debug for SenderInboxes<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SenderInboxes")
            .field("channel", &T::CHANNEL.path())
            .field("following", &self.followed.borrow().keys().collect::<Vec<_>>())
            .field("stats", &self.stats)
            .finish()
    }
}

impl<T: PerSenderMessage> SenderInboxes<T> {
    /// Receives `T`'s channel, following no robot yet. `ctx` sizes the QoS.
    pub fn create(names: &ServiceNames, ctx: &ValidationContext) -> Self {
        Self {
            names: names.clone(),
            qos: names.pubsub_qos(T::CHANNEL, ctx.robot_count()),
            robot_count: ctx.robot_count(),
            followed: RefCell::new(BTreeMap::new()),
            stats: RefCell::new(InboxStats::default()),
        }
    }

    /// Follows exactly the robots of `robots` (bit j = robot index j, robots of the team only):
    /// subscribes to the services of those not followed yet and drops the others. A new
    /// subscriber gets the sender's latest sample (history) once the sender updates its
    /// connections. Returns whether the set changed. On a failure the robots subscribed so far
    /// stay followed, and a later call retries the rest. Not to be called from a
    /// [`Self::drain`] callback.
    pub fn follow(&self, node: &Node<ipc::Service>, robots: u128) -> Result<bool, IpcError> {
        let wanted = robots & all_robots(self.robot_count as usize);
        if wanted == self.following() {
            return Ok(false);
        }
        let mut followed = self.followed.borrow_mut();
        followed.retain(|&j, _| wanted & (1u128 << j) != 0);
        for j in (0..128).filter(|&j| wanted & (1u128 << j) != 0) {
            if followed.contains_key(&j) {
                continue;
            }
            let name = data_service_name(&self.names, T::CHANNEL, Some(j))?;
            let service = open_publish_subscribe::<T>(node, &name, &self.qos)?;
            let subscriber = service.subscriber_builder().create().map_err(IpcError::service(&name, "create subscriber"))?;
            followed.insert(j, (service, subscriber));
        }
        Ok(true)
    }

    /// The robots followed (bit j = robot index j).
    pub fn following(&self) -> u128 {
        self.followed.borrow().keys().fold(0u128, |m, &j| m | 1u128 << j)
    }

    /// Like [`Inbox::drain`], over every followed robot's service in robot order. A sample that
    /// names another sender than the service's robot is invalid.
    pub fn drain<F: FnMut(&T)>(&self, ctx: &ValidationContext, on_message: F) -> usize {
        self.drain_from(ctx, u128::MAX, on_message)
    }

    /// Like [`Self::drain`], over the followed robots in `robots` only (bit j = robot index j):
    /// a robot waiting for the last of its neighbours need not look at the others again.
    pub fn drain_from<F: FnMut(&T)>(&self, ctx: &ValidationContext, robots: u128, mut on_message: F) -> usize {
        self.drain_wanted(ctx, robots, |msg| {
            on_message(msg);
            u128::MAX
        })
    }

    /// Like [`Self::drain_from`], for a caller that takes one sample per robot: `on_message`
    /// returns the robots still wanted after it, and a robot's queue is left as soon as its bit
    /// is clear (a later sample of it stays queued). An agent takes each neighbour's one
    /// measurement of a tick, and the receive that would find the queue empty walks its
    /// connections for nothing.
    pub fn drain_wanted(&self, ctx: &ValidationContext, robots: u128, mut on_message: impl FnMut(&T) -> u128) -> usize {
        let mut round = InboxStats::default();
        let max = max_per_drain(&self.qos);
        for (&robot, (_, subscriber)) in self.followed.borrow().iter().filter(|&(&j, _)| robots & (1u128 << j) != 0) {
            let accept = |msg: &T| {
                msg.validate(ctx)?;
                if msg.sender() as usize == robot {
                    Ok(())
                } else {
                    Err(InvalidMessage::Mismatch { field: "robot".into(), value: msg.sender().into(), expected: robot as u64 })
                }
            };
            let mut take = |msg: &T| if on_message(msg) & (1u128 << robot) == 0 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) };
            drain_subscriber(subscriber, max, &mut round, accept, &mut take);
        }
        let delivered = round.delivered as usize;
        self.stats.borrow_mut().add(round);
        delivered
    }

    /// Counters since creation, over all followed robots (a copy).
    pub fn stats(&self) -> InboxStats {
        self.stats.borrow().clone()
    }
}


