//! Why a message is refused: the one error every check and setter of the wire returns.

/// Why a message was rejected; `field` names the offending field (with indices, e.g.
/// `readings[3].values[5]`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidMessage {
    /// An index is not below its limit.
    #[error("field `{field}` = {value} is out of range (must be < {limit})")]
    OutOfRange {
        field: String,
        value: u64,
        limit: u64,
    },
    /// A count differs from the run's value.
    #[error("field `{field}` = {value} does not match the run (expected {expected})")]
    Mismatch {
        field: String,
        value: u64,
        expected: u64,
    },
    /// A count exceeds its limit.
    #[error("field `{field}` = {value} exceeds the limit {limit}")]
    TooLarge {
        field: String,
        value: u64,
        limit: u64,
    },
    /// A bitmask has bits at or above `count` set.
    #[error("field `{field}` = {mask:#x} has bits set at or above bit {count}")]
    MaskBeyondRange {
        field: String,
        mask: u128,
        count: u32,
    },
    /// A used float is NaN or infinite.
    #[error("field `{field}` = {value} is not finite")]
    NonFinite { field: String, value: f64 },
    /// A row count does not fit the sensor mask.
    #[error(
        "field `{field}` = {row_count} does not fit sensor mask {mask:#x} (expected {min}..={max} rows)"
    )]
    RowsInconsistent {
        field: String,
        row_count: u32,
        mask: u32,
        min: u32,
        max: u32,
    },
    /// A robot is its own neighbour.
    #[error("field `{field}` has robot {robot} as its own neighbour")]
    SelfLoop { field: String, robot: u32 },
    /// The adjacency is not symmetric.
    #[error(
        "field `{field}` is not symmetric: edge {from}–{to} is set in row {from} but not in row {to}"
    )]
    Asymmetric { field: String, from: u32, to: u32 },
    /// A `u32` that is not a value of the enum `kind`.
    #[error("field `{field}` = {value} is not a valid {kind}")]
    InvalidEnum {
        field: String,
        kind: &'static str,
        value: u32,
    },
    /// A `u8` flag other than 0 or 1.
    #[error("field `{field}` = {value} is not a flag (0 or 1)")]
    InvalidFlag { field: String, value: u8 },
    /// A 1-based id outside the run.
    #[error("field `{field}` = {value} is not an id of the run (must be in 1..={count})")]
    NotAnId { field: String, value: u64, count: u32 },
    /// A list that must be strictly ascending is not.
    #[error("field `{field}` is not in ascending order without repeats")]
    Unordered { field: String },
    /// A field the message's kind does not use is not zero.
    #[error("field `{field}` is not used by a `{kind}` decision and must be zero")]
    Unused { field: String, kind: &'static str },
}

impl InvalidMessage {
    /// The offending field, e.g. `readings[3].values[5]`.
    pub fn field(&self) -> &str {
        match self {
            Self::OutOfRange { field, .. }
            | Self::Mismatch { field, .. }
            | Self::TooLarge { field, .. }
            | Self::MaskBeyondRange { field, .. }
            | Self::NonFinite { field, .. }
            | Self::RowsInconsistent { field, .. }
            | Self::SelfLoop { field, .. }
            | Self::Asymmetric { field, .. }
            | Self::InvalidEnum { field, .. }
            | Self::InvalidFlag { field, .. }
            | Self::NotAnId { field, .. }
            | Self::Unordered { field }
            | Self::Unused { field, .. } => field,
        }
    }

    fn field_mut(&mut self) -> &mut String {
        match self {
            Self::OutOfRange { field, .. }
            | Self::Mismatch { field, .. }
            | Self::TooLarge { field, .. }
            | Self::MaskBeyondRange { field, .. }
            | Self::NonFinite { field, .. }
            | Self::RowsInconsistent { field, .. }
            | Self::SelfLoop { field, .. }
            | Self::Asymmetric { field, .. }
            | Self::InvalidEnum { field, .. }
            | Self::InvalidFlag { field, .. }
            | Self::NotAnId { field, .. }
            | Self::Unordered { field }
            | Self::Unused { field, .. } => field,
        }
    }

    /// Prefixes the field with `parent[index].` (errors of nested structs).
    pub(crate) fn within(mut self, parent: &str, index: usize) -> Self {
        let field = self.field_mut();
        *field = format!("{parent}[{index}].{field}");
        self
    }

    /// Appends `[index]` to the field (errors of array elements).
    pub(crate) fn within_index(mut self, index: usize) -> Self {
        self.field_mut().push_str(&format!("[{index}]"));
        self
    }
}
