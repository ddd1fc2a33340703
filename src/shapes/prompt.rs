//! The category prompt C: any word or phrase a user types ("mug", "coffee mug", "cracker
//! box", "power drill"), and the procedural family it names, if any.
//!
//! The eleven families of [`Category`] are the built-in generator's shape priors. A prompt
//! names a family by this rule, first match wins:
//!
//! 1. the normalised phrase (lowercase, `-` and `_` as spaces, single spaces) is a family's
//!    name or one of its names in [`NAMES`] ("frying pan", "skillet", "tumbler");
//! 2. a multi-word name of [`NAMES`] occurs in the phrase, longest first ("a red spray
//!    bottle" → `trigger_sprayer`);
//! 3. the head noun — the last word, singular ("mustard bottle" → "bottle", "cups" → "cup")
//!    — is a one-word name of [`NAMES`].
//!
//! Anything else ("cracker box", "skillet lid", "power drill", "banana") has no family and
//! goes to the category-agnostic generator ([`crate::generate::generic`]), whose parts are
//! the height bands of [`GENERIC_PARTS`].

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{Category, ShapeError};

/// Names of each family besides its own (`snake_case` written with spaces): what rule 1–3
/// match. One-word names serve as head nouns; multi-word ones match inside a phrase.
pub const NAMES: &[(&str, Category)] = &[
    ("coffee mug", Category::Mug),
    ("tea mug", Category::Mug),
    ("beer mug", Category::Mug),
    ("stein", Category::Mug),
    ("tumbler", Category::Cup),
    ("glass", Category::Cup),
    ("beaker", Category::Cup),
    ("teacup", Category::Mug),
    ("basin", Category::Bowl),
    ("flask", Category::Bottle),
    ("cylinder bottle", Category::CylinderBottle),
    ("jar", Category::CylinderBottle),
    ("can", Category::CylinderBottle),
    ("tin", Category::CylinderBottle),
    ("canister", Category::CylinderBottle),
    ("cleaver", Category::Knife),
    ("mallet", Category::Hammer),
    ("frying pan", Category::Fryingpan),
    ("pan", Category::Fryingpan),
    ("skillet", Category::Fryingpan),
    ("wok", Category::Fryingpan),
    ("turner", Category::Spatula),
    ("trigger sprayer", Category::TriggerSprayer),
    ("spray bottle", Category::TriggerSprayer),
    ("sprayer", Category::TriggerSprayer),
    ("marker", Category::Pen),
    ("pencil", Category::Pen),
    ("stylus", Category::Pen),
];

/// Part names of the category-agnostic prior: bands of the object's height along its up
/// axis, bottom to top (see [`height_band`]).
pub const GENERIC_PARTS: [&str; 4] = ["base", "middle", "shoulder", "top"];

/// The band of [`GENERIC_PARTS`] at relative height `t` (0 = lowest point, 1 = highest):
/// `base` below 30 %, `middle` 30–70 % (where a hand closes round a standing object),
/// `shoulder` 70–75 %, `top` from 75 % (rims, caps, spouts, triggers, heads). The YCB
/// benchmark's task rule takes the same bands (`eval::ycb`).
#[must_use]
pub fn height_band(t: f32) -> u32 {
    if t < 0.3 {
        0
    } else if t <= 0.7 {
        1
    } else if t < 0.75 {
        2
    } else {
        3
    }
}

/// Each point's [`height_band`] over the points' own extent along +y.
#[must_use]
pub fn height_bands(points: &[[f32; 3]]) -> Vec<u32> {
    let (lo, hi) = points
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[1]), hi.max(p[1]))
        });
    let h = (hi - lo).max(1e-9);
    points
        .iter()
        .map(|p| height_band((p[1] - lo) / h))
        .collect()
}

/// A category prompt: the text as given and the family it names (module docs).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct CategoryPrompt {
    text: String,
    family: Option<Category>,
}

impl CategoryPrompt {
    /// The prompt `text` (trimmed) and its family by the module's rule.
    ///
    /// # Errors
    /// [`ShapeError::InvalidParameter`] for an empty prompt.
    pub fn new(text: &str) -> Result<Self, ShapeError> {
        let text = text.trim();
        if text.is_empty() {
            return Err(ShapeError::InvalidParameter {
                name: "category",
                detail: "the category prompt is empty".into(),
            });
        }
        Ok(Self {
            text: text.to_owned(),
            family: family_of(text),
        })
    }

    /// The prompt as the user gave it.
    #[must_use]
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The procedural family it names, `None` for the category-agnostic prior.
    #[must_use]
    pub fn family(&self) -> Option<Category> {
        self.family
    }

    /// The prior that serves it: the family's name, or `generic`.
    #[must_use]
    pub fn prior_name(&self) -> &'static str {
        self.family.map_or("generic", Category::name)
    }

    /// The object's noun for sentences ("the cracker box"): the text, lowercased.
    #[must_use]
    pub fn noun(&self) -> String {
        normalise(&self.text)
    }

    /// This prompt served by the category-agnostic prior even when it names a family.
    #[must_use]
    pub fn generic(mut self) -> Self {
        self.family = None;
        self
    }
}

impl From<Category> for CategoryPrompt {
    fn from(c: Category) -> Self {
        Self {
            text: c.name().to_owned(),
            family: Some(c),
        }
    }
}

impl fmt::Display for CategoryPrompt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

impl FromStr for CategoryPrompt {
    type Err = ShapeError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

// A prompt is stored as its text (sessions written before prompts were free text hold a
// family's name, which reads back as that family).
impl Serialize for CategoryPrompt {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.text)
    }
}

impl<'de> Deserialize<'de> for CategoryPrompt {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        Self::new(&text).map_err(serde::de::Error::custom)
    }
}

fn normalise(text: &str) -> String {
    text.to_lowercase()
        .replace(['-', '_'], " ")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

/// A crude singular: "cups" → "cup", "knives" → "knife", "glasses" → "glass".
fn singular(word: &str) -> String {
    if let Some(s) = word.strip_suffix("ives") {
        return format!("{s}ife");
    }
    if let Some(s) = word.strip_suffix("sses") {
        return format!("{s}ss");
    }
    if let Some(s) = word.strip_suffix("shes") {
        return format!("{s}sh");
    }
    if word.len() > 3
        && !word.ends_with("ss")
        && let Some(s) = word.strip_suffix('s')
    {
        return s.to_owned();
    }
    word.to_owned()
}

fn family_of(text: &str) -> Option<Category> {
    let phrase = normalise(text);
    let own = |c: Category| c.name().replace('_', " ");
    let named = |name: &str| {
        Category::ALL
            .into_iter()
            .find(|&c| own(c) == name)
            .or_else(|| NAMES.iter().find(|(n, _)| *n == name).map(|&(_, c)| c))
    };
    // 1. The whole phrase.
    if let Some(c) = named(&phrase) {
        return Some(c);
    }
    // 2. A multi-word name inside it, longest first (whole words only).
    let padded = format!(" {phrase} ");
    let mut multi: Vec<(String, Category)> = Category::ALL
        .into_iter()
        .map(|c| (own(c), c))
        .chain(NAMES.iter().map(|&(n, c)| (n.to_owned(), c)))
        .filter(|(n, _)| n.contains(' '))
        .collect();
    multi.sort_by_key(|(n, _)| std::cmp::Reverse(n.len()));
    if let Some((_, c)) = multi
        .iter()
        .find(|(n, _)| padded.contains(&format!(" {n} ")))
    {
        return Some(*c);
    }
    // 3. The head noun.
    let head = phrase.rsplit(' ').next().map(singular)?;
    named(&head).filter(|_| !head.contains(' '))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn family(s: &str) -> Option<Category> {
        CategoryPrompt::new(s).unwrap().family()
    }

    #[test]
    fn families_by_name_phrase_and_head_noun() {
        assert_eq!(family("mug"), Some(Category::Mug));
        assert_eq!(family("Cylinder_Bottle"), Some(Category::CylinderBottle));
        assert_eq!(family("frying pan"), Some(Category::Fryingpan));
        assert_eq!(family("coffee mug"), Some(Category::Mug));
        assert_eq!(family("a red spray bottle"), Some(Category::TriggerSprayer));
        assert_eq!(family("mustard bottle"), Some(Category::Bottle));
        assert_eq!(family("cups"), Some(Category::Cup));
        assert_eq!(family("kitchen knives"), Some(Category::Knife));
        assert_eq!(family("cracker box"), None);
        assert_eq!(family("skillet lid"), None);
        assert_eq!(family("power drill"), None);
        assert_eq!(family("banana"), None);
        // Only whole words: "canister" is a jar, "scan" is nothing.
        assert_eq!(family("scan"), None);
    }

    #[test]
    fn a_prompt_is_stored_as_its_text() {
        let p = CategoryPrompt::new("  cracker box ").unwrap();
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(json, "\"cracker box\"");
        let back: CategoryPrompt = serde_json::from_str(&json).unwrap();
        assert_eq!(back, p);
        let old: CategoryPrompt = serde_json::from_str("\"trigger_sprayer\"").unwrap();
        assert_eq!(old.family(), Some(Category::TriggerSprayer));
        assert!(serde_json::from_str::<CategoryPrompt>("\" \"").is_err());
        assert_eq!(p.prior_name(), "generic");
        assert_eq!(CategoryPrompt::from(Category::Mug).generic().family(), None);
    }

    #[test]
    fn height_bands_match_their_names() {
        assert_eq!(GENERIC_PARTS[height_band(0.1) as usize], "base");
        assert_eq!(GENERIC_PARTS[height_band(0.5) as usize], "middle");
        assert_eq!(GENERIC_PARTS[height_band(0.72) as usize], "shoulder");
        assert_eq!(GENERIC_PARTS[height_band(0.9) as usize], "top");
    }
}
