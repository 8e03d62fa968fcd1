//! Room types and the object priors that furnish them: which objects a room of each type holds, how likely and
//! how many. The same table is the SALI paper's per-room "object weight dictionary" `w` ([`object_weights`]),
//! which the imagination module uses to refine semantics as `e · (1 + w)`.

use serde::{Deserialize, Serialize};

use crate::semantics::{NUM_CLASSES, class_id};

/// Matterport3D region types used by the generator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoomType {
    /// Region `k`.
    Kitchen,
    /// Region `a`.
    Bathroom,
    /// Region `b`.
    Bedroom,
    /// Region `l`.
    LivingRoom,
    /// Region `d`.
    DiningRoom,
    /// Region `h`.
    Hallway,
    /// Region `j`.
    LaundryRoom,
    /// Region `o`.
    Office,
    /// Region `c`.
    Closet,
    /// Region `e`.
    Entryway,
    /// Region `f`.
    FamilyRoom,
}

/// How big a room of a type tends to be (the generator gives large types the large rectangles).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SizeClass {
    /// Living rooms, kitchens, ...
    Large,
    /// Bedrooms, offices, ...
    Medium,
    /// Bathrooms, closets, ...
    Small,
}

impl RoomType {
    /// Every room type, in a fixed order (the index of the room-type one-hot code).
    pub const ALL: [RoomType; 11] = [
        RoomType::Kitchen,
        RoomType::Bathroom,
        RoomType::Bedroom,
        RoomType::LivingRoom,
        RoomType::DiningRoom,
        RoomType::Hallway,
        RoomType::LaundryRoom,
        RoomType::Office,
        RoomType::Closet,
        RoomType::Entryway,
        RoomType::FamilyRoom,
    ];

    /// The words instructions use for it (each is a room term of `sali_eval::subsets`).
    pub fn name(self) -> &'static str {
        match self {
            RoomType::Kitchen => "kitchen",
            RoomType::Bathroom => "bathroom",
            RoomType::Bedroom => "bedroom",
            RoomType::LivingRoom => "living room",
            RoomType::DiningRoom => "dining room",
            RoomType::Hallway => "hallway",
            RoomType::LaundryRoom => "laundry room",
            RoomType::Office => "office",
            RoomType::Closet => "closet",
            RoomType::Entryway => "entryway",
            RoomType::FamilyRoom => "family room",
        }
    }

    /// Matterport3D's one-letter region label (`house_segmentations/*.house`).
    pub fn region_label(self) -> char {
        match self {
            RoomType::Kitchen => 'k',
            RoomType::Bathroom => 'a',
            RoomType::Bedroom => 'b',
            RoomType::LivingRoom => 'l',
            RoomType::DiningRoom => 'd',
            RoomType::Hallway => 'h',
            RoomType::LaundryRoom => 'j',
            RoomType::Office => 'o',
            RoomType::Closet => 'c',
            RoomType::Entryway => 'e',
            RoomType::FamilyRoom => 'f',
        }
    }

    /// Index in [`RoomType::ALL`].
    pub fn index(self) -> usize {
        RoomType::ALL.iter().position(|&t| t == self).unwrap_or(0)
    }

    /// Typical size.
    pub fn size_class(self) -> SizeClass {
        match self {
            RoomType::Kitchen | RoomType::LivingRoom | RoomType::FamilyRoom | RoomType::DiningRoom => SizeClass::Large,
            RoomType::Bedroom | RoomType::Office | RoomType::Hallway => SizeClass::Medium,
            RoomType::Bathroom | RoomType::LaundryRoom | RoomType::Closet | RoomType::Entryway => SizeClass::Small,
        }
    }
}

/// Where an object goes in its room.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// On the floor, its back against a wall (bed, counter, sofa, ...).
    AgainstWall,
    /// On the floor, away from the walls (table, plant, ...).
    Free,
    /// Hung on a wall at a height (picture, mirror, tv, towel).
    OnWall,
}

/// Solid shape of an object kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeKind {
    /// Axis-aligned box.
    Box,
    /// Vertical cylinder.
    Cylinder,
}

/// One kind of object the generator can place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectKind {
    /// Fine-grained name, as instructions say it (each is an object term of `sali_eval::subsets`).
    pub name: &'static str,
    /// mpcat40 class name.
    pub category: &'static str,
    /// Where it goes.
    pub placement: Placement,
    /// Its shape.
    pub shape: ShapeKind,
    /// Width along the wall (or diameter) in metres, min and max.
    pub width: [f64; 2],
    /// Depth away from the wall in metres, min and max.
    pub depth: [f64; 2],
    /// Height in metres, min and max.
    pub height: [f64; 2],
    /// Height of the bottom above the floor (for objects on walls), metres.
    pub lift: f64,
    /// Verbs of REVERIE-style goals for this object ("open the ...").
    pub actions: &'static [&'static str],
}

const GENERIC: &[&str] = &["clean", "wipe down", "dust"];

macro_rules! kind {
    ($name:expr, $cat:expr, $place:ident, $shape:ident, $w:expr, $d:expr, $h:expr, $lift:expr, $actions:expr) => {
        ObjectKind {
            name: $name,
            category: $cat,
            placement: Placement::$place,
            shape: ShapeKind::$shape,
            width: $w,
            depth: $d,
            height: $h,
            lift: $lift,
            actions: $actions,
        }
    };
}

/// The object catalogue.
pub const OBJECT_KINDS: &[ObjectKind] = &[
    kind!(
        "refrigerator",
        "appliances",
        AgainstWall,
        Box,
        [0.7, 0.9],
        [0.65, 0.75],
        [1.7, 1.9],
        0.0,
        &["open", "clean"]
    ),
    kind!("oven", "appliances", AgainstWall, Box, [0.6, 0.76], [0.6, 0.65], [0.85, 0.92], 0.0, &["open", "clean"]),
    kind!("counter", "counter", AgainstWall, Box, [1.2, 2.4], [0.6, 0.65], [0.88, 0.92], 0.0, &["wipe down", "clean"]),
    kind!(
        "sink",
        "sink",
        AgainstWall,
        Box,
        [0.6, 0.9],
        [0.5, 0.6],
        [0.85, 0.9],
        0.0,
        &["clean", "turn off the tap at"]
    ),
    kind!("dishwasher", "appliances", AgainstWall, Box, [0.6, 0.6], [0.6, 0.6], [0.85, 0.88], 0.0, &["open", "empty"]),
    kind!("stool", "stool", Free, Cylinder, [0.35, 0.45], [0.35, 0.45], [0.6, 0.75], 0.0, &["move", "bring me"]),
    kind!("toilet", "toilet", AgainstWall, Box, [0.38, 0.45], [0.65, 0.72], [0.75, 0.8], 0.0, &["clean", "flush"]),
    kind!("bathtub", "bathtub", AgainstWall, Box, [1.5, 1.7], [0.7, 0.8], [0.55, 0.6], 0.0, &["clean", "fill"]),
    kind!("shower", "shower", AgainstWall, Box, [0.8, 1.0], [0.8, 1.0], [2.0, 2.1], 0.0, &["clean", "turn on"]),
    kind!("towel", "towel", OnWall, Box, [0.4, 0.7], [0.04, 0.06], [0.5, 0.8], 0.9, &["bring me", "replace", "fold"]),
    kind!("mirror", "mirror", OnWall, Box, [0.5, 1.0], [0.03, 0.04], [0.6, 0.9], 1.15, &["clean", "wipe"]),
    kind!("bed", "bed", AgainstWall, Box, [1.4, 1.8], [1.9, 2.1], [0.5, 0.65], 0.0, &["make", "change the sheets on"]),
    kind!(
        "nightstand",
        "chest_of_drawers",
        AgainstWall,
        Box,
        [0.4, 0.5],
        [0.4, 0.45],
        [0.5, 0.6],
        0.0,
        &["open", "dust"]
    ),
    kind!("wardrobe", "cabinet", AgainstWall, Box, [0.9, 1.6], [0.55, 0.62], [1.9, 2.1], 0.0, &["open", "close"]),
    kind!("dresser", "chest_of_drawers", AgainstWall, Box, [0.9, 1.3], [0.45, 0.5], [0.8, 1.0], 0.0, &["open", "dust"]),
    kind!("sofa", "sofa", AgainstWall, Box, [1.8, 2.4], [0.85, 0.95], [0.8, 0.9], 0.0, &["sit on", "vacuum"]),
    kind!("armchair", "chair", Free, Box, [0.75, 0.9], [0.75, 0.9], [0.85, 1.0], 0.0, &["sit on", "move"]),
    kind!("tv", "tv_monitor", OnWall, Box, [0.9, 1.4], [0.06, 0.08], [0.55, 0.8], 1.0, &["turn on", "turn off"]),
    kind!("coffee table", "table", Free, Box, [0.9, 1.2], [0.5, 0.65], [0.4, 0.45], 0.0, &["clear", "wipe"]),
    kind!("plant", "plant", Free, Cylinder, [0.35, 0.5], [0.35, 0.5], [0.8, 1.4], 0.0, &["water", "move"]),
    kind!("picture", "picture", OnWall, Box, [0.5, 1.1], [0.03, 0.04], [0.4, 0.8], 1.35, &["straighten", "dust"]),
    kind!("lamp", "lighting", Free, Cylinder, [0.3, 0.4], [0.3, 0.4], [1.45, 1.7], 0.0, &["turn on", "turn off"]),
    kind!("fireplace", "fireplace", AgainstWall, Box, [1.2, 1.6], [0.4, 0.5], [1.0, 1.2], 0.0, &["clean", "sweep"]),
    kind!("bookshelf", "shelving", AgainstWall, Box, [0.8, 1.2], [0.3, 0.4], [1.8, 2.0], 0.0, &["dust", "tidy"]),
    kind!("dining table", "table", Free, Box, [1.4, 2.0], [0.85, 1.0], [0.74, 0.77], 0.0, &["set", "clear", "wipe"]),
    kind!("chair", "chair", Free, Box, [0.42, 0.5], [0.45, 0.52], [0.85, 0.95], 0.0, &["move", "push in"]),
    kind!("cabinet", "cabinet", AgainstWall, Box, [0.8, 1.6], [0.4, 0.5], [0.8, 1.0], 0.0, &["open", "dust"]),
    kind!(
        "washing machine",
        "appliances",
        AgainstWall,
        Box,
        [0.6, 0.6],
        [0.6, 0.65],
        [0.85, 0.9],
        0.0,
        &["open", "empty"]
    ),
    kind!("dryer", "appliances", AgainstWall, Box, [0.6, 0.6], [0.6, 0.65], [0.85, 0.9], 0.0, &["open", "empty"]),
    kind!("hamper", "objects", Free, Cylinder, [0.4, 0.5], [0.4, 0.5], [0.55, 0.65], 0.0, &["empty", "bring me"]),
    kind!("shelf", "shelving", AgainstWall, Box, [0.8, 1.4], [0.35, 0.45], [1.6, 1.9], 0.0, &["tidy", "dust"]),
    kind!("desk", "table", AgainstWall, Box, [1.1, 1.5], [0.6, 0.75], [0.72, 0.76], 0.0, &["tidy", "clear"]),
    kind!("clothes", "clothes", AgainstWall, Box, [0.8, 1.4], [0.45, 0.55], [1.0, 1.5], 0.0, &["fold", "bring me"]),
    kind!("bench", "seating", AgainstWall, Box, [1.0, 1.4], [0.4, 0.45], [0.45, 0.5], 0.0, &["sit on", "wipe"]),
    kind!("vase", "objects", Free, Cylinder, [0.25, 0.35], [0.25, 0.35], [0.5, 0.8], 0.0, GENERIC),
];

/// The catalogue entry of a fine-grained name.
pub fn object_kind(name: &str) -> Option<&'static ObjectKind> {
    OBJECT_KINDS.iter().find(|k| k.name == name)
}

/// One row of the priors table: in a room of this type, the object appears with `probability`, `count` times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// Fine-grained object name (a key of [`OBJECT_KINDS`]).
    pub object: &'static str,
    /// Probability that the room has it at all.
    pub probability: f64,
    /// Inclusive range of copies when present.
    pub count: [u32; 2],
}

macro_rules! p {
    ($object:expr, $probability:expr, $lo:expr, $hi:expr) => {
        Prior { object: $object, probability: $probability, count: [$lo, $hi] }
    };
}

/// The priors of a room type, most important first (placement follows this order, so big items get space first).
pub fn priors(room: RoomType) -> &'static [Prior] {
    match room {
        RoomType::Kitchen => &[
            p!("refrigerator", 0.95, 1, 1),
            p!("counter", 1.0, 1, 2),
            p!("oven", 0.9, 1, 1),
            p!("sink", 0.9, 1, 1),
            p!("dishwasher", 0.4, 1, 1),
            p!("stool", 0.4, 1, 3),
            p!("plant", 0.2, 1, 1),
            p!("picture", 0.2, 1, 1),
        ],
        RoomType::Bathroom => &[
            p!("toilet", 0.95, 1, 1),
            p!("sink", 0.95, 1, 1),
            p!("bathtub", 0.6, 1, 1),
            p!("shower", 0.4, 1, 1),
            p!("mirror", 0.9, 1, 1),
            p!("towel", 0.85, 1, 2),
            p!("cabinet", 0.2, 1, 1),
        ],
        RoomType::Bedroom => &[
            p!("bed", 1.0, 1, 1),
            p!("nightstand", 0.8, 1, 2),
            p!("wardrobe", 0.7, 1, 1),
            p!("dresser", 0.5, 1, 1),
            p!("lamp", 0.5, 1, 1),
            p!("picture", 0.6, 1, 2),
            p!("mirror", 0.3, 1, 1),
            p!("plant", 0.2, 1, 1),
            p!("armchair", 0.2, 1, 1),
        ],
        RoomType::LivingRoom => &[
            p!("sofa", 1.0, 1, 2),
            p!("coffee table", 0.9, 1, 1),
            p!("tv", 0.8, 1, 1),
            p!("armchair", 0.6, 1, 2),
            p!("fireplace", 0.3, 1, 1),
            p!("bookshelf", 0.4, 1, 1),
            p!("plant", 0.6, 1, 2),
            p!("lamp", 0.5, 1, 1),
            p!("picture", 0.8, 1, 3),
        ],
        RoomType::DiningRoom => &[
            p!("dining table", 1.0, 1, 1),
            p!("chair", 1.0, 2, 6),
            p!("cabinet", 0.5, 1, 1),
            p!("picture", 0.7, 1, 2),
            p!("plant", 0.4, 1, 1),
            p!("vase", 0.3, 1, 1),
        ],
        RoomType::Hallway => &[
            p!("picture", 0.8, 1, 3),
            p!("plant", 0.4, 1, 1),
            p!("bench", 0.3, 1, 1),
            p!("cabinet", 0.3, 1, 1),
            p!("mirror", 0.3, 1, 1),
        ],
        RoomType::LaundryRoom => &[
            p!("washing machine", 1.0, 1, 1),
            p!("dryer", 0.8, 1, 1),
            p!("sink", 0.4, 1, 1),
            p!("shelf", 0.6, 1, 1),
            p!("hamper", 0.6, 1, 1),
            p!("towel", 0.3, 1, 1),
        ],
        RoomType::Office => &[
            p!("desk", 1.0, 1, 1),
            p!("chair", 0.9, 1, 1),
            p!("bookshelf", 0.8, 1, 2),
            p!("lamp", 0.5, 1, 1),
            p!("plant", 0.4, 1, 1),
            p!("picture", 0.5, 1, 1),
        ],
        RoomType::Closet => &[p!("shelf", 0.9, 1, 2), p!("clothes", 0.9, 1, 2), p!("hamper", 0.3, 1, 1)],
        RoomType::Entryway => &[
            p!("bench", 0.6, 1, 1),
            p!("mirror", 0.5, 1, 1),
            p!("plant", 0.5, 1, 1),
            p!("cabinet", 0.4, 1, 1),
            p!("picture", 0.4, 1, 1),
        ],
        RoomType::FamilyRoom => &[
            p!("sofa", 1.0, 1, 1),
            p!("tv", 0.9, 1, 1),
            p!("armchair", 0.5, 1, 2),
            p!("coffee table", 0.7, 1, 1),
            p!("bookshelf", 0.5, 1, 1),
            p!("plant", 0.5, 1, 1),
            p!("picture", 0.6, 1, 2),
            p!("lamp", 0.4, 1, 1),
        ],
    }
}

/// Objects that stand together in a room of one type (a kitchen's counter run, a bed with its nightstands and lamp,
/// a toilet beside a sink under a mirror): when a room draws its ensemble, every member is placed, next to the
/// members placed before it where the room allows; when it does not, each member but the first (the room's defining
/// piece: the bed, the counter) appears only with [`ENSEMBLE_ABSENT_FACTOR`] × its prior probability. So a glimpse
/// of one member predicts the others.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ensemble {
    /// The room type.
    pub room: RoomType,
    /// Members in placement order (each a key of [`OBJECT_KINDS`] with a prior in this room type).
    pub objects: &'static [&'static str],
    /// Probability that a room of this type has the ensemble.
    pub probability: f64,
}

/// A member's prior probability is scaled by this in a room without its ensemble.
pub const ENSEMBLE_ABSENT_FACTOR: f64 = 0.25;

/// Every ensemble (at most one per room type).
pub const ENSEMBLES: &[Ensemble] = &[
    Ensemble { room: RoomType::Kitchen, objects: &["counter", "sink", "oven", "refrigerator"], probability: 0.85 },
    Ensemble { room: RoomType::Bedroom, objects: &["bed", "nightstand", "lamp"], probability: 0.7 },
    Ensemble { room: RoomType::Bathroom, objects: &["toilet", "sink", "mirror"], probability: 0.8 },
    Ensemble { room: RoomType::LivingRoom, objects: &["sofa", "coffee table", "tv"], probability: 0.7 },
    Ensemble { room: RoomType::FamilyRoom, objects: &["sofa", "coffee table", "tv"], probability: 0.6 },
    Ensemble { room: RoomType::Office, objects: &["desk", "chair", "lamp"], probability: 0.7 },
    Ensemble { room: RoomType::LaundryRoom, objects: &["washing machine", "dryer"], probability: 0.8 },
];

/// The ensemble of a room type, if it has one.
pub fn ensemble(room: RoomType) -> Option<&'static Ensemble> {
    ENSEMBLES.iter().find(|e| e.room == room)
}

/// Probability that a room of type `room` holds `prior`'s object at all, ensembles included.
pub fn presence_probability(room: RoomType, prior: &Prior) -> f64 {
    match ensemble(room) {
        Some(e) if e.objects.get(1..).unwrap_or_default().contains(&prior.object) => {
            e.probability + (1.0 - e.probability) * ENSEMBLE_ABSENT_FACTOR * prior.probability
        }
        _ => prior.probability,
    }
}

/// The paper's object weight dictionary `w` for a room type: per mpcat40 id, the expected number of objects of that
/// class in such a room (presence probability, ensembles included, × mean count, summed over the priors), scaled so the largest weight is 1.
/// Structural classes (wall, floor, ceiling, door, window) get 0: every room has them.
pub fn object_weights(room: RoomType) -> [f32; NUM_CLASSES] {
    let mut weights = [0.0f64; NUM_CLASSES];
    for prior in priors(room) {
        if let Some(id) = object_kind(prior.object).and_then(|k| class_id(k.category)) {
            let mean_count = f64::from(prior.count[0] + prior.count[1]) / 2.0;
            weights[usize::from(id)] += presence_probability(room, prior) * mean_count;
        }
    }
    let max = weights.iter().copied().fold(0.0, f64::max);
    weights.map(|w| if max > 0.0 { (w / max) as f32 } else { 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_prior_names_a_catalogued_object_with_a_valid_class() {
        for room in RoomType::ALL {
            for prior in priors(room) {
                let kind = object_kind(prior.object).unwrap_or_else(|| panic!("{} not catalogued", prior.object));
                assert!(class_id(kind.category).is_some(), "{} has bad class {}", kind.name, kind.category);
                assert!(prior.count[0] >= 1 && prior.count[0] <= prior.count[1]);
                assert!((0.0..=1.0).contains(&prior.probability));
            }
        }
    }

    #[test]
    fn names_are_terms_of_the_paper_lexicon() {
        for room in RoomType::ALL {
            let counts = sali_eval::subsets::count_terms(room.name());
            assert_eq!((counts.rooms, counts.objects), (1, 0), "{}", room.name());
        }
        for kind in OBJECT_KINDS {
            let counts = sali_eval::subsets::count_terms(kind.name);
            assert_eq!((counts.rooms, counts.objects), (0, 1), "{}", kind.name);
        }
    }

    #[test]
    fn ensembles_name_objects_of_their_room() {
        for e in ENSEMBLES {
            assert_eq!(ENSEMBLES.iter().filter(|o| o.room == e.room).count(), 1, "{:?}", e.room);
            for name in e.objects {
                let prior = priors(e.room).iter().find(|p| p.object == *name);
                assert!(prior.is_some(), "{name} has no prior in a {:?}", e.room);
                let prior = prior.unwrap_or(&priors(e.room)[0]);
                let p = presence_probability(e.room, prior);
                assert!(p >= e.probability.min(prior.probability) && p <= 1.0, "{name}: {p}");
            }
        }
    }

    #[test]
    fn weights_follow_the_priors() {
        let kitchen = object_weights(RoomType::Kitchen);
        let appliances = usize::from(class_id("appliances").unwrap_or(0));
        let bed = usize::from(class_id("bed").unwrap_or(0));
        assert_eq!(kitchen[appliances], 1.0);
        assert_eq!(kitchen[bed], 0.0);
        assert!(object_weights(RoomType::Bedroom)[bed] >= 0.5);
        assert!(RoomType::ALL.iter().all(|&r| object_weights(r).iter().all(|w| (0.0..=1.0).contains(w))));
        assert_eq!(kitchen[usize::from(crate::semantics::class::WALL)], 0.0);
    }
}
