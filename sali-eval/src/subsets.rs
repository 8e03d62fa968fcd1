//! The SALI paper's instruction subsets (Table 6): which instructions talk about rooms, objects, or both.
//!
//! * **S1** — at least 2 room terms and no object term (rooms-only guidance);
//! * **S2** — at least 2 object terms and no room term (objects-only guidance);
//! * **S3** — at least 4 room and object terms together (rich guidance).
//!
//! Terms are counted as occurrences in the lower-cased instruction, longest match first (`living room` is one room
//! term, `coffee table` one object term), with plural nouns reduced to their singular. The lexicons below cover the
//! Matterport3D region categories and the mpcat40 object categories, plus the synonyms and furniture nouns frequent in
//! R2R's instructions. Structural surfaces (wall, floor, ceiling) and generic words (room, area, way) are not terms:
//! nearly every instruction has them.

use serde::{Deserialize, Serialize};

/// Room terms (Matterport region types and their R2R synonyms), singular.
pub const ROOM_TERMS: &[&str] = &[
    "attic",
    "balcony",
    "bar",
    "basement",
    "bathroom",
    "bedroom",
    "closet",
    "corridor",
    "courtyard",
    "deck",
    "den",
    "dining area",
    "dining room",
    "entrance",
    "entry",
    "entryway",
    "family room",
    "foyer",
    "game room",
    "garage",
    "garden",
    "guest room",
    "gym",
    "hall",
    "hallway",
    "kitchen",
    "landing",
    "laundry",
    "laundry room",
    "library",
    "living area",
    "living room",
    "lobby",
    "loft",
    "lounge",
    "master bedroom",
    "mudroom",
    "nursery",
    "office",
    "pantry",
    "patio",
    "playroom",
    "porch",
    "powder room",
    "rec room",
    "restroom",
    "sauna",
    "sitting area",
    "sitting room",
    "spa",
    "stair",
    "stairs",
    "staircase",
    "stairway",
    "stairwell",
    "storage room",
    "studio",
    "study",
    "sunroom",
    "terrace",
    "tv room",
    "utility room",
    "veranda",
    "walkway",
    "washroom",
    "workout room",
    "yard",
];

/// Object terms (mpcat40 categories, their fine-grained names and R2R synonyms), singular.
pub const OBJECT_TERMS: &[&str] = &[
    "arch",
    "archway",
    "armchair",
    "artwork",
    "banister",
    "basket",
    "bathtub",
    "bar stool",
    "bed",
    "bench",
    "bike",
    "blanket",
    "blind",
    "bookcase",
    "bookshelf",
    "bottle",
    "bowl",
    "box",
    "cabinet",
    "candle",
    "carpet",
    "chair",
    "chandelier",
    "chest",
    "clock",
    "closet door",
    "clothes",
    "coffee table",
    "column",
    "computer",
    "console",
    "couch",
    "counter",
    "countertop",
    "crib",
    "cupboard",
    "curtain",
    "cushion",
    "desk",
    "dining table",
    "dishwasher",
    "door",
    "doorway",
    "drawer",
    "dresser",
    "dryer",
    "easel",
    "end table",
    "fan",
    "faucet",
    "fireplace",
    "flower",
    "fountain",
    "fridge",
    "frame",
    "glass door",
    "grill",
    "hamper",
    "island",
    "lamp",
    "light",
    "mantle",
    "mat",
    "microwave",
    "mirror",
    "monitor",
    "nightstand",
    "night stand",
    "ottoman",
    "oven",
    "painting",
    "photo",
    "photograph",
    "piano",
    "picture",
    "pillar",
    "pillow",
    "plant",
    "pool",
    "pool table",
    "portrait",
    "poster",
    "pot",
    "printer",
    "rack",
    "rail",
    "railing",
    "range",
    "refrigerator",
    "rug",
    "screen",
    "sculpture",
    "shelf",
    "shelving",
    "shower",
    "sink",
    "sliding door",
    "sofa",
    "speaker",
    "statue",
    "stool",
    "stove",
    "table",
    "tapestry",
    "television",
    "toilet",
    "towel",
    "treadmill",
    "tree",
    "tub",
    "tv",
    "urn",
    "vase",
    "vanity",
    "wardrobe",
    "washer",
    "washing machine",
    "window",
];

/// Counts of room and object terms in one instruction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TermCounts {
    /// Room terms found.
    pub rooms: usize,
    /// Object terms found.
    pub objects: usize,
}

/// One of the paper's instruction subsets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Subset {
    /// ≥ 2 room terms, no object term.
    S1,
    /// ≥ 2 object terms, no room term.
    S2,
    /// ≥ 4 room + object terms.
    S3,
}

impl Subset {
    /// All subsets, in table order.
    pub const ALL: [Subset; 3] = [Subset::S1, Subset::S2, Subset::S3];

    /// Whether an instruction with these counts belongs to the subset.
    pub fn contains(self, c: TermCounts) -> bool {
        match self {
            Subset::S1 => c.rooms >= 2 && c.objects == 0,
            Subset::S2 => c.objects >= 2 && c.rooms == 0,
            Subset::S3 => c.rooms + c.objects >= 4,
        }
    }

    /// Short description for tables.
    pub fn describe(self) -> &'static str {
        match self {
            Subset::S1 => "rooms only (>=2 room terms, no object term)",
            Subset::S2 => "objects only (>=2 object terms, no room term)",
            Subset::S3 => "rich (>=4 room + object terms)",
        }
    }
}

impl std::fmt::Display for Subset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{self:?}")
    }
}

/// A noun's singular by English spelling rules, enough for the lexicon's words.
fn singular(word: &str) -> std::borrow::Cow<'_, str> {
    if word.len() <= 3 || word.ends_with("ss") || word == "stairs" {
        return word.into();
    }
    if let Some(stem) = word.strip_suffix("ies") {
        return format!("{stem}y").into();
    }
    if let Some(stem) = word.strip_suffix("ves") {
        return format!("{stem}f").into();
    }
    for suffix in ["ches", "shes", "xes", "sses"] {
        if word.ends_with(suffix) {
            return word[..word.len() - 2].to_owned().into();
        }
    }
    match word.strip_suffix('s') {
        Some(stem) => stem.to_owned().into(),
        None => word.into(),
    }
}

fn tokens(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_alphanumeric() && c != '\'')
        .filter(|t| !t.is_empty())
        .map(|t| t.trim_matches('\'').to_lowercase())
        .filter(|t| !t.is_empty())
        .collect()
}

fn lookup(term: &str) -> Option<bool> {
    let is = |list: &[&str], t: &str| list.contains(&t);
    let singular_term = match term.rsplit_once(' ') {
        Some((head, last)) => format!("{head} {}", singular(last)),
        None => singular(term).into_owned(),
    };
    for t in [term, singular_term.as_str()] {
        if is(ROOM_TERMS, t) {
            return Some(true);
        }
        if is(OBJECT_TERMS, t) {
            return Some(false);
        }
    }
    None
}

/// Count room and object terms in `instruction`.
pub fn count_terms(instruction: &str) -> TermCounts {
    let toks = tokens(instruction);
    let mut counts = TermCounts::default();
    let mut i = 0;
    while i < toks.len() {
        let bigram = toks.get(i + 1).map(|next| format!("{} {next}", toks[i]));
        let (hit, width) = match bigram.as_deref().and_then(lookup) {
            Some(is_room) => (Some(is_room), 2),
            None => (lookup(&toks[i]), 1),
        };
        match hit {
            Some(true) => counts.rooms += 1,
            Some(false) => counts.objects += 1,
            None => {}
        }
        i += width;
    }
    counts
}

/// The subsets an instruction belongs to.
pub fn classify(instruction: &str) -> Vec<Subset> {
    let counts = count_terms(instruction);
    Subset::ALL.into_iter().filter(|s| s.contains(counts)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_compound_terms_once() {
        let c = count_terms("Walk through the living room past the coffee tables and into the kitchen.");
        assert_eq!(c, TermCounts { rooms: 2, objects: 1 });
    }

    #[test]
    fn plurals_and_case() {
        assert_eq!(count_terms("Pass the Chairs, the shelves and two Bathrooms"), TermCounts { rooms: 1, objects: 2 });
        assert_eq!(count_terms("go up the stairs"), TermCounts { rooms: 1, objects: 0 });
    }

    #[test]
    fn subsets_follow_the_paper() {
        assert_eq!(classify("Leave the bedroom and wait in the hallway."), [Subset::S1]);
        assert_eq!(classify("Go past the sofa and stop at the lamp."), [Subset::S2]);
        assert_eq!(
            classify("Exit the bedroom, walk past the bed and the lamp, and stop in the kitchen by the fridge."),
            [Subset::S3]
        );
        assert!(classify("Walk forward and stop.").is_empty());
        // Rooms only, but four of them: both S1 and S3.
        assert_eq!(classify("bedroom hallway kitchen bathroom"), [Subset::S1, Subset::S3]);
    }

    #[test]
    fn the_papers_examples() {
        assert_eq!(classify("Walk through hallway and towards restroom."), [Subset::S1]);
        assert_eq!(classify("Turn left at the oven and past the fridge."), [Subset::S2]);
        assert_eq!(
            classify("Past the door next to the TV in the living room, then walk into the kitchen."),
            [Subset::S3]
        );
    }

    #[test]
    fn lexicons_have_no_overlap_or_duplicates() {
        let mut all: Vec<&str> = ROOM_TERMS.iter().chain(OBJECT_TERMS).copied().collect();
        let n = all.len();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), n);
    }
}
