//! What a run's records say, for people: the summary and time series ([`summary`]), the figures
//! of the paper's Figs. 5–7 ([`figures`], on the one plotting set-up of [`plotting`]), the files
//! they are written to ([`outputs`]), and the same outputs regenerated from a recording alone
//! ([`replay`]).

pub mod figures;
pub mod outputs;
pub mod plotting;
pub mod replay;
pub mod summary;

pub use summary::Summary;
