//! The task lexicon: which parts of an object a task sentence asks the hand to grasp.
//!
//! This is the built-in `parts` region detector's vocabulary (DESIGN §1, stage 4): the
//! paper's task text G ("pour water from the mug") becomes one of OakInk's four intents
//! and the part labels of the grasp region. The parts are where the *grasping* hand goes —
//! for a hand-over, the giver's grasp, which leaves the part the receiver needs free.
//!
//! | category | use: verbs → parts | hold | liftup | handover |
//! |---|---|---|---|---|
//! | mug | drink, sip, pour, fill → handle | body, handle | body, handle | body |
//! | cup | drink, sip, pour, fill → body | body | body | body |
//! | bowl | eat, pour, scoop, serve, stir, mix, fill, empty → body | body | body | body |
//! | bottle | pour, drink, sip, fill, shake → body; open, unscrew, uncap, close, twist → cap | body | body, neck | neck, cap |
//! | `cylinder_bottle` | pour, drink, sip, fill, shake → body; open, unscrew, uncap, close, twist → cap | body | body | cap |
//! | knife | cut, slice, chop, carve, dice, peel, spread, mince, trim → handle | handle | handle | blade |
//! | hammer | hammer, hit, strike, pound, nail, knock, smash, bang, tap, swing → handle | handle | handle | head |
//! | fryingpan | fry, cook, flip, toss, saute, sear, stir, scramble, heat → handle | handle | handle | body |
//! | spatula | flip, turn, scoop, stir, spread, scrape, serve, fry, cook → handle | handle | handle | blade |
//! | `trigger_sprayer` | spray, squirt, mist, spritz, clean, water, pull → head, trigger; open, unscrew → neck | body | body | body |
//! | pen | write, draw, sign, sketch, scribble, mark, doodle, click → barrel; uncap, open, close → cap | barrel | barrel | cap |
//!
//! Words for every category: `use` → the use parts; hold: hold, grasp, grab, grip, clutch,
//! take, keep; liftup: lift, pick … up, raise, carry, hoist; handover: hand … over,
//! hand off, hand the/it/me/him/her/them, give, pass, offer, deliver.
//!
//! Matching: the sentence is lowercased and split into words; words and lexicon entries
//! are reduced to the same crude stem ("pouring", "pours", "poured" → "pour"; "slices",
//! "slicing" → "slic"), and irregular forms (drank, wrote, held, gave …) are listed.
//! Phrases written `a … b` allow up to three words between. When several intents match,
//! the most specific wins: handover, then use, then liftup, then hold ("pick up the mug
//! and drink" is a use; "lift the knife and give it to her" a hand-over).
//!
//! An explicitly named grasp location overrides the lexicon's parts: a part word (or a
//! synonym: grip → handle, lid → cap, collar → neck …) after a locative (by, at, around,
//! on, near, onto) or a holding verb, with determiners between ("hold the mug by its
//! body", "grab the cap"). "cut with the blade" names the tool's working part, not the
//! grasp, and does not override.
//!
//! When nothing matches, the result falls back to the category's use parts with
//! `fallback = true`, so the UI can say the text was not understood.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::Category;

/// OakInk's grasp intents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Intent {
    /// Functional grasp to use the object (OakInk action 0001).
    #[serde(rename = "use")]
    Use,
    /// Stable grasp to hold it (0002).
    #[serde(rename = "hold")]
    Hold,
    /// Grasp to lift it up (0003).
    #[serde(rename = "liftup")]
    LiftUp,
    /// Grasp to hand it over to someone (0004).
    #[serde(rename = "handover")]
    HandOver,
}

impl Intent {
    /// All intents, in OakInk's order.
    pub const ALL: [Self; 4] = [Self::Use, Self::Hold, Self::LiftUp, Self::HandOver];

    /// OakInk's name: use, hold, liftup, handover.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Use => "use",
            Self::Hold => "hold",
            Self::LiftUp => "liftup",
            Self::HandOver => "handover",
        }
    }

    /// OakInk's action id ("0001" … "0004").
    #[must_use]
    pub fn oakink_id(self) -> &'static str {
        match self {
            Self::Use => "0001",
            Self::Hold => "0002",
            Self::LiftUp => "0003",
            Self::HandOver => "0004",
        }
    }

    /// Precedence when a sentence matches several intents (higher wins).
    fn precedence(self) -> u8 {
        match self {
            Self::HandOver => 3,
            Self::Use => 2,
            Self::LiftUp => 1,
            Self::Hold => 0,
        }
    }
}

impl fmt::Display for Intent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An intent name that is not OakInk's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown intent {0:?} (expected use, hold, liftup or handover, or 0001-0004)")]
pub struct UnknownIntent(pub String);

impl FromStr for Intent {
    type Err = UnknownIntent;

    /// Accepts OakInk's names and ids, and `lift_up`, `lift`, `hand_over`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s
            .trim()
            .to_ascii_lowercase()
            .replace(['-', ' '], "_")
            .as_str()
        {
            "use" | "0001" => Ok(Self::Use),
            "hold" | "0002" => Ok(Self::Hold),
            "liftup" | "lift_up" | "lift" | "0003" => Ok(Self::LiftUp),
            "handover" | "hand_over" | "0004" => Ok(Self::HandOver),
            _ => Err(UnknownIntent(s.to_owned())),
        }
    }
}

/// What [`task_parts`] understood of a task sentence.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskParts {
    /// The intent (the most specific matched; `Use` on fallback).
    pub intent: Intent,
    /// Part names to grasp, in the category's part order.
    pub parts: Vec<String>,
    /// Lexicon entries that matched, in the order they occur in the sentence
    /// (phrases as written in the lexicon; named grasp locations as "by the handle").
    pub matched: Vec<String>,
    /// Nothing matched: `parts` are the category's use parts by default.
    pub fallback: bool,
}

/// A lexicon entry: phrases (`a … b` = gap of up to three words), the intent, and its
/// parts (`None` = the category's parts for that intent).
struct Verb {
    phrases: &'static [&'static str],
    intent: Intent,
    parts: Option<&'static [&'static str]>,
}

/// Per-category vocabulary.
struct Lexicon {
    /// Parts per intent, in [`Intent::ALL`] order.
    defaults: [&'static [&'static str]; 4],
    verbs: &'static [Verb],
    /// Words naming a part: (word, part).
    synonyms: &'static [(&'static str, &'static str)],
}

const GENERIC: &[Verb] = &[
    Verb {
        phrases: &["use", "utilize", "operate"],
        intent: Intent::Use,
        parts: None,
    },
    Verb {
        phrases: &[
            "hold", "held", "grasp", "grab", "grip", "clutch", "take", "took", "keep",
        ],
        intent: Intent::Hold,
        parts: None,
    },
    Verb {
        phrases: &["lift", "liftup", "pick … up", "raise", "carry", "hoist"],
        intent: Intent::LiftUp,
        parts: None,
    },
    Verb {
        phrases: &[
            "hand … over",
            "handover",
            "hand off",
            "hand the",
            "hand it",
            "hand me",
            "hand him",
            "hand her",
            "hand them",
            "hand this",
            "hand that",
            "give",
            "gave",
            "given",
            "pass",
            "offer",
            "deliver",
        ],
        intent: Intent::HandOver,
        parts: None,
    },
];

const DRINK: &[&str] = &["drink", "drank", "drunk", "sip", "pour", "fill"];
const VESSEL_SYNONYMS: &[(&str, &str)] = &[
    ("body", "body"),
    ("side", "body"),
    ("wall", "body"),
    ("rim", "body"),
    ("handle", "handle"),
    ("grip", "handle"),
    ("ear", "handle"),
];
const BOTTLE_SYNONYMS: &[(&str, &str)] = &[
    ("body", "body"),
    ("side", "body"),
    ("neck", "neck"),
    ("cap", "cap"),
    ("lid", "cap"),
    ("top", "cap"),
];
const OPEN: &[&str] = &[
    "open", "unscrew", "uncap", "close", "twist", "screw", "unseal",
];
const TOOL_SYNONYMS: &[(&str, &str)] = &[
    ("handle", "handle"),
    ("grip", "handle"),
    ("haft", "handle"),
    ("hilt", "handle"),
    ("blade", "blade"),
    ("edge", "blade"),
    ("spine", "blade"),
    ("head", "head"),
    ("body", "body"),
    ("pan", "body"),
];

const MUG: Lexicon = Lexicon {
    defaults: [
        &["handle"],
        &["body", "handle"],
        &["body", "handle"],
        &["body"],
    ],
    verbs: &[Verb {
        phrases: DRINK,
        intent: Intent::Use,
        parts: Some(&["handle"]),
    }],
    synonyms: VESSEL_SYNONYMS,
};

const CUP: Lexicon = Lexicon {
    defaults: [&["body"], &["body"], &["body"], &["body"]],
    verbs: &[Verb {
        phrases: DRINK,
        intent: Intent::Use,
        parts: Some(&["body"]),
    }],
    synonyms: VESSEL_SYNONYMS,
};

const BOWL: Lexicon = Lexicon {
    defaults: [&["body"], &["body"], &["body"], &["body"]],
    verbs: &[Verb {
        phrases: &[
            "eat", "ate", "pour", "scoop", "serve", "stir", "mix", "fill", "empty",
        ],
        intent: Intent::Use,
        parts: Some(&["body"]),
    }],
    synonyms: VESSEL_SYNONYMS,
};

const BOTTLE: Lexicon = Lexicon {
    defaults: [&["body"], &["body"], &["body", "neck"], &["neck", "cap"]],
    verbs: &[
        Verb {
            phrases: &["pour", "drink", "drank", "sip", "fill", "shake"],
            intent: Intent::Use,
            parts: Some(&["body"]),
        },
        Verb {
            phrases: OPEN,
            intent: Intent::Use,
            parts: Some(&["cap"]),
        },
    ],
    synonyms: BOTTLE_SYNONYMS,
};

const CYLINDER_BOTTLE: Lexicon = Lexicon {
    defaults: [&["body"], &["body"], &["body"], &["cap"]],
    verbs: BOTTLE.verbs,
    synonyms: BOTTLE_SYNONYMS,
};

const KNIFE: Lexicon = Lexicon {
    defaults: [&["handle"], &["handle"], &["handle"], &["blade"]],
    verbs: &[Verb {
        phrases: &[
            "cut", "slice", "chop", "carve", "dice", "peel", "spread", "mince", "trim",
        ],
        intent: Intent::Use,
        parts: Some(&["handle"]),
    }],
    synonyms: TOOL_SYNONYMS,
};

const HAMMER: Lexicon = Lexicon {
    defaults: [&["handle"], &["handle"], &["handle"], &["head"]],
    verbs: &[Verb {
        phrases: &[
            "hammer", "hit", "strike", "struck", "pound", "nail", "knock", "smash", "bang", "tap",
            "swing", "swung",
        ],
        intent: Intent::Use,
        parts: Some(&["handle"]),
    }],
    synonyms: TOOL_SYNONYMS,
};

const FRYINGPAN: Lexicon = Lexicon {
    defaults: [&["handle"], &["handle"], &["handle"], &["body"]],
    verbs: &[Verb {
        phrases: &[
            "fry", "cook", "flip", "toss", "saute", "sear", "stir", "scramble", "heat",
        ],
        intent: Intent::Use,
        parts: Some(&["handle"]),
    }],
    synonyms: TOOL_SYNONYMS,
};

const SPATULA: Lexicon = Lexicon {
    defaults: [&["handle"], &["handle"], &["handle"], &["blade"]],
    verbs: &[Verb {
        phrases: &[
            "flip", "turn", "scoop", "stir", "spread", "scrape", "serve", "fry", "cook",
        ],
        intent: Intent::Use,
        parts: Some(&["handle"]),
    }],
    synonyms: TOOL_SYNONYMS,
};

const TRIGGER_SPRAYER: Lexicon = Lexicon {
    defaults: [&["head", "trigger"], &["body"], &["body"], &["body"]],
    verbs: &[
        Verb {
            phrases: &[
                "spray", "squirt", "mist", "spritz", "clean", "water", "pull",
            ],
            intent: Intent::Use,
            parts: Some(&["head", "trigger"]),
        },
        Verb {
            phrases: &["open", "unscrew"],
            intent: Intent::Use,
            parts: Some(&["neck"]),
        },
    ],
    synonyms: &[
        ("body", "body"),
        ("bottle", "body"),
        ("neck", "neck"),
        ("collar", "neck"),
        ("cap", "neck"),
        ("head", "head"),
        ("trigger", "trigger"),
        ("lever", "trigger"),
        ("nozzle", "nozzle"),
        ("spout", "nozzle"),
    ],
};

const PEN: Lexicon = Lexicon {
    defaults: [&["barrel"], &["barrel"], &["barrel"], &["cap"]],
    verbs: &[
        Verb {
            phrases: &[
                "write", "wrote", "written", "draw", "drew", "sign", "sketch", "scribble", "mark",
                "doodle", "click",
            ],
            intent: Intent::Use,
            parts: Some(&["barrel"]),
        },
        Verb {
            phrases: &["uncap", "open", "close"],
            intent: Intent::Use,
            parts: Some(&["cap"]),
        },
    ],
    synonyms: &[
        ("barrel", "barrel"),
        ("body", "barrel"),
        ("shaft", "barrel"),
        ("grip", "barrel"),
        ("cap", "cap"),
        ("clip", "cap"),
        ("lid", "cap"),
    ],
};

/// The category-agnostic vocabulary (prompts that name no family): parts are the height
/// bands of [`super::prompt::GENERIC_PARTS`]. Every family's use verbs are use verbs here, and
/// use grasps the top (where rims, caps, triggers, heads and spouts are on a standing
/// object), hold and lift the middle, hand-over the base (leaving the top to the receiver).
const GENERIC_LEX: Lexicon = Lexicon {
    defaults: [&["top"], &["middle"], &["middle"], &["base"]],
    verbs: &[Verb {
        phrases: &[
            "drink", "drank", "drunk", "sip", "pour", "fill", "open", "unscrew", "uncap", "close",
            "twist", "screw", "unseal", "cut", "slice", "chop", "peel", "squeeze", "spray",
            "squirt", "press", "push", "pull", "turn", "flip", "stir", "scoop", "hammer", "hit",
            "strike", "pound", "write", "draw", "drill", "stack", "eat", "serve", "shake", "wipe",
            "clean",
        ],
        intent: Intent::Use,
        parts: None,
    }],
    synonyms: &[
        ("top", "top"),
        ("rim", "top"),
        ("cap", "top"),
        ("lid", "top"),
        ("head", "top"),
        ("tip", "top"),
        ("spout", "top"),
        ("mouth", "top"),
        ("knob", "top"),
        ("trigger", "top"),
        ("stem", "top"),
        ("middle", "middle"),
        ("body", "middle"),
        ("side", "middle"),
        ("waist", "middle"),
        ("handle", "middle"),
        ("grip", "middle"),
        ("neck", "shoulder"),
        ("shoulder", "shoulder"),
        ("bottom", "base"),
        ("base", "base"),
        ("foot", "base"),
    ],
};

fn lexicon(category: Category) -> &'static Lexicon {
    match category {
        Category::Mug => &MUG,
        Category::Cup => &CUP,
        Category::Bowl => &BOWL,
        Category::Bottle => &BOTTLE,
        Category::CylinderBottle => &CYLINDER_BOTTLE,
        Category::Knife => &KNIFE,
        Category::Hammer => &HAMMER,
        Category::Fryingpan => &FRYINGPAN,
        Category::Spatula => &SPATULA,
        Category::TriggerSprayer => &TRIGGER_SPRAYER,
        Category::Pen => &PEN,
    }
}

/// The parts `category` offers for `intent` when no verb says more.
#[must_use]
pub fn intent_parts(category: Category, intent: Intent) -> &'static [&'static str] {
    let i = Intent::ALL
        .iter()
        .position(|&x| x == intent)
        .unwrap_or_default();
    lexicon(category).defaults[i]
}

/// Words that are never matched (pronouns whose crude stem would collide: "us" ≠ "use").
const NEVER_MATCH: &[&str] = &["us", "is", "as", "was", "has", "its", "his", "this", "not"];
/// Words skipped between a locative or holding verb and a named part.
const DETERMINERS: &[&str] = &[
    "the", "its", "it's", "his", "her", "their", "a", "an", "this", "that", "my", "your", "our",
];
/// Words before a part that make it the named grasp location.
const LOCATIVES: &[&str] = &["by", "at", "around", "on", "near", "onto", "via"];

/// The crude suffix stemmer both the sentence and the lexicon go through; it only has to
/// send inflections of one word to the same string.
fn stem(word: &str) -> String {
    if NEVER_MATCH.contains(&word) {
        return String::new();
    }
    let len = word.chars().count();
    let undouble = |s: &str| -> String {
        let mut cs: Vec<char> = s.chars().collect();
        if let [.., a, b] = cs[..]
            && a == b
            && a.is_alphabetic()
            && !"aeiouylsz".contains(a)
        {
            cs.pop();
        }
        cs.into_iter().collect()
    };
    if len >= 5
        && let Some(s) = word.strip_suffix("ing")
    {
        return undouble(s);
    }
    if len >= 4
        && let Some(s) = word
            .strip_suffix("ied")
            .or_else(|| word.strip_suffix("ies"))
    {
        return format!("{s}y");
    }
    if len >= 4
        && let Some(s) = word.strip_suffix("ed")
    {
        return undouble(s);
    }
    if len >= 4
        && let Some(s) = word.strip_suffix("es")
    {
        return s.to_owned();
    }
    if len >= 4
        && !word.ends_with("ss")
        && let Some(s) = word.strip_suffix('s')
    {
        return s.to_owned();
    }
    if len >= 3
        && let Some(s) = word.strip_suffix('e')
    {
        return s.to_owned();
    }
    word.to_owned()
}

fn words(text: &str) -> Vec<String> {
    text.to_lowercase()
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .map(|w| w.trim_matches('\''))
        .filter(|w| !w.is_empty())
        .map(str::to_owned)
        .collect()
}

/// Token indices where `phrase` ("pour", "pick … up", "hand off") starts among the stems.
fn find_phrase(stems: &[String], phrase: &str) -> Vec<usize> {
    // A "…" between two words allows a gap of up to three words.
    let mut pattern: Vec<(String, bool)> = Vec::new();
    let mut gap = false;
    for w in phrase.split_whitespace() {
        if w == "…" {
            gap = true;
        } else {
            pattern.push((stem(w), gap));
            gap = false;
        }
    }
    let Some((first, rest)) = pattern.split_first() else {
        return Vec::new();
    };
    let mut starts = Vec::new();
    'start: for i in (0..stems.len()).filter(|&i| stems[i] == first.0) {
        let mut at = i;
        for (w, gap) in rest {
            let reach = if *gap { 4 } else { 1 };
            match (at + 1..=(at + reach).min(stems.len() - 1)).find(|&j| stems[j] == *w) {
                Some(j) => at = j,
                None => continue 'start,
            }
        }
        starts.push(i);
    }
    starts
}

/// Which parts of a `category` object the task `sentence` asks to grasp, and under which
/// intent (see the module docs for the table and the matching rules).
#[must_use]
pub fn task_parts(category: Category, sentence: &str) -> TaskParts {
    let noun = category.name();
    task_parts_in(lexicon(category), category.parts(), noun, sentence)
}

/// [`task_parts`] for any prompt: its family's lexicon, or for a prompt that names none the
/// category-agnostic one (the height bands `base`, `middle`, `shoulder`, `top`: use → top,
/// hold and lift → middle, hand-over → base; a named part — rim, cap, handle, bottom … —
/// picks its band).
#[must_use]
pub fn task_parts_for(prompt: &super::CategoryPrompt, sentence: &str) -> TaskParts {
    if let Some(c) = prompt.family() {
        return task_parts(c, sentence);
    }
    let noun = prompt.noun();
    let head = noun.rsplit(' ').next().unwrap_or_default();
    task_parts_in(&GENERIC_LEX, &super::prompt::GENERIC_PARTS, head, sentence)
}

fn task_parts_in(lex: &Lexicon, all_parts: &[&str], noun: &str, sentence: &str) -> TaskParts {
    let raw = words(sentence);
    let stems: Vec<String> = raw.iter().map(|w| stem(w)).collect();
    let defaults = |intent: Intent| {
        let i = Intent::ALL
            .iter()
            .position(|&x| x == intent)
            .unwrap_or_default();
        lex.defaults[i]
    };

    // (position in the sentence, entry text, intent, parts)
    let noun = stem(noun);
    let mut hits: Vec<(usize, String, Intent, &'static [&'static str])> = Vec::new();
    for verb in lex.verbs.iter().chain(GENERIC) {
        for phrase in verb.phrases {
            for at in find_phrase(&stems, phrase) {
                // "the hammer" is the object, "to hammer" the task.
                let is_noun =
                    stems[at] == noun && at > 0 && DETERMINERS.contains(&raw[at - 1].as_str());
                if is_noun {
                    continue;
                }
                let parts = verb.parts.unwrap_or_else(|| defaults(verb.intent));
                hits.push((at, (*phrase).to_owned(), verb.intent, parts));
            }
        }
    }
    // One entry per word and intent: the longest phrase ("hand … over" over "hand the").
    hits.sort_by(|a, b| {
        (a.0, a.2, std::cmp::Reverse(a.1.len()), &a.1).cmp(&(
            b.0,
            b.2,
            std::cmp::Reverse(b.1.len()),
            &b.1,
        ))
    });
    hits.dedup_by(|a, b| a.0 == b.0 && a.2 == b.2);

    // Named grasp locations: a part word after a locative or a holding verb.
    let holding: Vec<String> = GENERIC[1].phrases.iter().map(|p| stem(p)).collect();
    let mut named: Vec<&'static str> = Vec::new();
    let mut named_text: Vec<(usize, String)> = Vec::new();
    for (i, s) in stems.iter().enumerate() {
        let Some(&(_, part)) = lex
            .synonyms
            .iter()
            .find(|(w, p)| stem(w) == *s && all_parts.contains(p))
        else {
            continue;
        };
        let mut j = i;
        while j > 0 && DETERMINERS.contains(&raw[j - 1].as_str()) {
            j -= 1;
        }
        if j == 0 {
            continue;
        }
        let cue = j - 1;
        if LOCATIVES.contains(&raw[cue].as_str()) || holding.contains(&stems[cue]) {
            if !named.contains(&part) {
                named.push(part);
            }
            named_text.push((cue, raw[cue..=i].join(" ")));
        }
    }

    let best = hits.iter().map(|h| h.2).max_by_key(|i| i.precedence());
    let fallback = best.is_none() && named.is_empty();
    let intent = best.unwrap_or(if fallback { Intent::Use } else { Intent::Hold });
    let wanted: Vec<&str> = if !named.is_empty() {
        named
    } else if fallback {
        defaults(Intent::Use).to_vec()
    } else {
        hits.iter()
            .filter(|h| h.2 == intent)
            .flat_map(|h| h.3.iter().copied())
            .collect()
    };
    let parts = all_parts
        .iter()
        .filter(|p| wanted.contains(p))
        .map(|p| (*p).to_owned())
        .collect();

    let mut matched: Vec<(usize, String)> = hits.into_iter().map(|h| (h.0, h.1)).collect();
    matched.extend(named_text);
    matched.sort();
    matched.dedup_by(|a, b| a.1 == b.1);
    TaskParts {
        intent,
        parts,
        matched: matched.into_iter().map(|m| m.1).collect(),
        fallback,
    }
}

/// Which points of a part-labelled cloud (its `part` label attribute) lie on `parts`; every
/// point when the cloud has no part labels (the whole shape is the region then).
#[must_use]
pub fn part_mask(cloud: &crate::cloud::PointCloud, parts: &[&str]) -> Vec<bool> {
    match cloud.labels(crate::cloud::PART) {
        Some((labels, names)) => labels
            .iter()
            .map(|&l| {
                names
                    .get(l as usize)
                    .is_some_and(|n| parts.contains(&n.as_str()))
            })
            .collect(),
        None => vec![true; cloud.len()],
    }
}

/// The sentence for `intent` on `category` (one the lexicon reads as that intent).
#[must_use]
pub fn task_sentence(category: Category, intent: Intent) -> String {
    intent_sentence(&category.name().replace('_', " "), intent)
}

/// The sentence of `intent` on an object named `object` ("hold the cracker box"): the
/// form of [`task_sentence`] for objects outside the families.
#[must_use]
pub fn intent_sentence(object: &str, intent: Intent) -> String {
    match intent {
        Intent::Use => format!("use the {object}"),
        Intent::Hold => format!("hold the {object}"),
        Intent::LiftUp => format!("lift up the {object}"),
        Intent::HandOver => format!("hand over the {object}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stems_join_inflections() {
        for (a, b) in [
            ("pouring", "pour"),
            ("pours", "pour"),
            ("poured", "pour"),
            ("cutting", "cut"),
            ("slices", "slice"),
            ("slicing", "sliced"),
            ("writing", "write"),
            ("stirring", "stir"),
            ("fries", "fry"),
            ("carrying", "carry"),
            ("passes", "pass"),
            ("filled", "fill"),
            ("using", "use"),
        ] {
            assert_eq!(stem(a), stem(b), "{a} vs {b}");
        }
        assert_ne!(stem("us"), stem("use"));
    }

    #[test]
    fn gap_phrases() {
        let s: Vec<String> = words("Hand the red knife over, please")
            .iter()
            .map(|w| stem(w))
            .collect();
        assert_eq!(find_phrase(&s, "hand … over"), vec![0]);
        assert!(find_phrase(&s, "hand off").is_empty());
    }

    #[test]
    fn every_default_part_exists() {
        for c in Category::ALL {
            let lex = lexicon(c);
            let known = |p: &&str| c.parts().contains(p);
            assert!(
                lex.defaults
                    .iter()
                    .all(|d| !d.is_empty() && d.iter().all(known)),
                "{c}"
            );
            for v in lex.verbs {
                assert!(v.parts.is_none_or(|ps| ps.iter().all(known)), "{c}");
            }
        }
    }
}
