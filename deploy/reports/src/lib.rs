//! What a run's records say, for people: the summary and time series ([`summary`]), the figures
//! of the paper's Figs. 5–7 ([`figures`], on the one plotting set-up of [`plotting`]), the files
//! they are written to ([`outputs`]), the same outputs regenerated from a recording alone
//! ([`replay`]), and the top view of a recording's 3D scene ([`scene_view`]).

pub mod figures;
pub mod outputs;
pub mod plotting;
pub mod replay;
pub mod scene_view;
pub mod summary;

pub use summary::Summary;
