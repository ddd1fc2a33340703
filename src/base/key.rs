//! Content fingerprints: the pipeline's cache keys, a session's stage fingerprints and the
//! files a stage reads outside its parameters all come from here, so that one input gives
//! one key wherever it is computed.

use serde::Serialize;
use sha2::{Digest, Sha256};

/// A SHA-256 cache key.
pub type Key = [u8; 32];

/// The key of `parts` (length-prefixed, so concatenations cannot collide).
#[must_use]
pub fn key_of(parts: &[&[u8]]) -> Key {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finalize().into()
}

/// JSON bytes of a value, for keys and fingerprints. Every pipeline type serialises (a
/// failure would be a bug: non-string map keys, which these types do not have).
#[must_use]
pub fn json_bytes<T: Serialize>(value: &T) -> Vec<u8> {
    serde_json::to_vec(value).unwrap_or_else(|e| {
        tracing::warn!("cannot serialise a cache key part: {e}");
        Vec::new()
    })
}

/// A fingerprint of files outside the parameters that a stage reads (an import directory,
/// an external program): each file's name, size and modification time, sorted, so that
/// editing a file there re-runs the stage. Unreadable entries contribute nothing (the stage
/// itself reports them).
#[must_use]
pub fn files_fingerprint(path: &std::path::Path) -> Vec<u8> {
    let stamp = |p: &std::path::Path| -> Option<String> {
        let m = std::fs::metadata(p).ok()?;
        let t = m
            .modified()
            .ok()?
            .duration_since(std::time::UNIX_EPOCH)
            .ok()?
            .as_nanos();
        Some(format!("{}|{}|{t}\n", p.display(), m.len()))
    };
    let mut lines: Vec<String> = match std::fs::read_dir(path) {
        Ok(entries) => entries
            .filter_map(Result::ok)
            .filter_map(|e| stamp(&e.path()))
            .collect(),
        Err(_) => stamp(path).into_iter().collect(),
    };
    lines.sort();
    lines.concat().into_bytes()
}

/// Lower-case hex of a key.
#[must_use]
pub fn hex(key: &Key) -> String {
    use std::fmt::Write;
    key.iter().fold(String::with_capacity(64), |mut s, b| {
        let _ = write!(s, "{b:02x}"); // writing to a String cannot fail
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_are_length_prefixed() {
        assert_ne!(key_of(&[b"ab", b"c"]), key_of(&[b"a", b"bc"]));
        assert_eq!(key_of(&[b"ab", b"c"]), key_of(&[b"ab", b"c"]));
    }

    #[test]
    fn hex_is_64_lower_case_digits() {
        let h = hex(&key_of(&[b"x"]));
        assert_eq!(h.len(), 64);
        assert!(
            h.chars()
                .all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase())
        );
    }
}
