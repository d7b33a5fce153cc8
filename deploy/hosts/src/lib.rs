//! A run spread over hosts: host layouts ([`layout`]), the network namespaces that simulate hosts
//! on one machine ([`netns`]), the iceoryx2 config of a host's bridge ([`bridge_config`]), and
//! running one host's share (`resmon host`) or every host of a layout here (`resmon run
//! --hosts`) ([`run`]).

pub mod bridge_config;
pub mod faults;
pub mod layout;
pub mod netns;
pub mod run;

pub use run::{run, HostsError};
