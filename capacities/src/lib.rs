//! The fixed capacities of resmon, in one place for the model (which validates scenarios against
//! them) and the wire (whose `#[repr(C)]` arrays they size). No dependencies, so that neither
//! the mathematics nor the wire types need the other to agree on them.

/// Most robots in a team of the runtime: a graph row and a set of robots are one `u128` bitset
/// of the fixed-size wire messages.
pub const MAX_ROBOTS: usize = 128;
/// Most robots the planner plans for (`resmon plan` instances, generated benchmark teams): its
/// graphs are word bitsets of any size; this bound keeps a dense graph at 2 MiB and the JSON
/// adjacency matrix of an instance at 16.8 M entries.
pub const MAX_PLANNER_ROBOTS: usize = 4096;
/// Most sensor types in a catalogue, so that a set of them fits a `u32` bitmask.
pub const MAX_SENSOR_TYPES: usize = 32;
/// Largest exogenous-process state a message carries.
pub const MAX_STATE_DIM: usize = 64;
/// Most measurement rows one robot may produce per tick (all its sensors together).
pub const MAX_ROWS_PER_ROBOT: usize = 64;
