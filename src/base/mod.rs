//! The bottom layer: plumbing that many modules share and that depends on no other module
//! of the crate.
//!
//! - [`key`]: content fingerprints — SHA-256 cache keys of length-prefixed parts, JSON bytes
//!   of a value for such keys, and a fingerprint of files outside the parameters (an
//!   import directory, an external program) so that editing them re-runs a stage.

pub mod key;

pub use key::{Key, files_fingerprint, hex, json_bytes, key_of};
