//! What every resmon process runs on, around the wire types of `ipc_types`:
//! [`transport`] ([`Outbox`]/[`Inbox`] over iceoryx2, node creation, cleanup), [`wait`] (a
//! WaitSet with deadlines and pacing), [`shell`] (the common command line, readiness and
//! heartbeats, logging) and [`records`] (the run's JSONL and stats files, and the base station's
//! records with their [`ipc_types::BaseDecision`] messages).

pub mod records;
pub mod shell;
pub mod transport;
pub mod wait;

pub use transport::{
    CleanupReport, Doorbell, EventService, Inbox, InboxStats, IpcError, Outbox, PubSubService, SenderInboxes, WakeupSource,
    cleanup_stale_resources, create_node, open_event, open_publish_subscribe,
};
