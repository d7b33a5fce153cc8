//! Every message that crosses a resmon process boundary, the names of the services that carry
//! them (under a per-run prefix) and the iceoryx2 configuration each process uses.
//!
//! Payloads are `#[repr(C)]`, `ZeroCopySend`, fixed capacity, and carry a versioned type name so
//! that an incompatible binary is refused rather than misread. Each type has a validation
//! function; receivers drop and count invalid messages instead of panicking.
