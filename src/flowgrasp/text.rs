//! The built-in task-text encoder (`builtin-hash-v1`): feature hashing of words and word pairs.
//!
//! CLIP cannot ship, and `FlowGrasp` only needs a condition that tells the task sentences of its
//! training lexicon apart and maps rephrasings that share words close together. Feature
//! hashing does that deterministically, with no vocabulary file:
//! - lowercase, split on anything that is not a letter or digit;
//! - each word adds ±1 (sign and slot from its FNV-1a 64-bit hash) at slot `h mod 64`, each
//!   adjacent word pair ±0.5 the same way;
//! - the vector is scaled to unit length (all zeros for a sentence without words).
//!
//! Hand-written because it is twenty lines and must stay bit-stable across crate versions
//! (the shipped model was trained on these vectors).

/// Length of the built-in embedding.
pub const TEXT_DIM: usize = 64;

/// The encoder's name, written into models trained on it (`tosc.text_encoder`).
pub const BUILTIN_ENCODER: &str = "builtin-hash-v1";

/// FNV-1a, 64 bit (stable, unlike `std`'s hasher).
fn fnv1a(parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for &b in *part {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn add(v: &mut [f32; TEXT_DIM], h: u64, weight: f32) {
    // Invariant: the modulus keeps the slot below TEXT_DIM (64), so the cast is lossless.
    #[allow(clippy::cast_possible_truncation)]
    let slot = (h % TEXT_DIM as u64) as usize;
    let sign = if h >> 63 == 1 { -1.0 } else { 1.0 };
    v[slot] += sign * weight;
}

/// The words of a sentence as the encoder sees them.
#[must_use]
pub fn words(sentence: &str) -> Vec<String> {
    sentence
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

/// Embeds a task sentence (see the module docs).
#[must_use]
pub fn embed(sentence: &str) -> [f32; TEXT_DIM] {
    let words = words(sentence);
    let mut v = [0.0f32; TEXT_DIM];
    for w in &words {
        add(&mut v, fnv1a(&[b"w:", w.as_bytes()]), 1.0);
    }
    for pair in words.windows(2) {
        add(
            &mut v,
            fnv1a(&[b"p:", pair[0].as_bytes(), b" ", pair[1].as_bytes()]),
            0.5,
        );
    }
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if norm > 0.0 {
        for x in &mut v {
            *x /= norm;
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cos(a: &[f32; TEXT_DIM], b: &[f32; TEXT_DIM]) -> f32 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn unit_length_and_deterministic() {
        let a = embed("Pour water from the mug");
        let n: f32 = a.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-5);
        assert_eq!(a, embed("pour  WATER, from the mug!"));
        assert_eq!(embed("  ,. "), [0.0; TEXT_DIM]);
    }

    #[test]
    fn shared_words_are_closer_than_different_tasks() {
        let pour = embed("pour water from the mug");
        let pour2 = embed("pour tea from the mug");
        let hand = embed("hand over the hammer");
        assert!(cos(&pour, &pour2) > 0.5, "{}", cos(&pour, &pour2));
        assert!(cos(&pour, &hand) < cos(&pour, &pour2));
    }

    #[test]
    fn known_hash_values_stay_stable() {
        // FNV-1a 64 reference values: the empty input and "a".
        assert_eq!(fnv1a(&[]), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(&[b"a"]), 0xaf63_dc4c_8601_ec8c);
    }
}
