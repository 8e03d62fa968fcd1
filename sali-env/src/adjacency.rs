//! Room-adjacency priors: which room types open into which, as data the floor-plan generator samples from and the
//! imagination models and documentation can read.
//!
//! Each unordered pair of room types has an [`Affinity`], the relative odds that a door joins two rooms of those types
//! when the floor plan lets them share a wall. The generator treats it as a distribution, not a rule: an excluded
//! pair still gets a door when a house has no other way to join its rooms, and a related pair need not be joined.
//!
//! Where the table comes from: common residential floor-plan practice (a public zone of entry, living, dining and
//! kitchen near the front door; a private zone of bedrooms and bathrooms behind a hallway; service rooms such as
//! laundry and closets off the kitchen, hallway or bedroom they serve), as in the bubble diagrams and adjacency
//! matrices of architectural programming. Measured statistics exist in public floor-plan data sets (RPLAN, LIFULL
//! HOME'S); they are not reachable from this machine, so no number here is taken from them. Each row's note says
//! why; the odds are ours, chosen so that related pairs stand out (lift ≥ 2 over independence) and excluded pairs
//! are rare (lift ≤ 0.5), as `cargo xtask world-stats` measures.

use crate::priors::RoomType;

/// How strongly two room types tend to share a door.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Affinity {
    /// The pair is avoided (a kitchen opening into a bathroom or a bedroom).
    Excluded,
    /// Possible but uncommon (a bedroom opening into the living room).
    Rare,
    /// No preference either way.
    Neutral,
    /// Frequent: hubs joining the rooms they serve (a hallway and an office).
    Common,
    /// The pairs that define a floor plan: kitchen–dining, dining–living, bedroom–en-suite bathroom, ...
    Related,
}

impl Affinity {
    /// Relative odds of a door, as the generator weighs it.
    pub fn odds(self) -> f64 {
        match self {
            Affinity::Excluded => 0.01,
            Affinity::Rare => 0.15,
            Affinity::Neutral => 1.0,
            Affinity::Common => 3.0,
            Affinity::Related => 12.0,
        }
    }

    /// Lower-case name, as `world-stats` prints it.
    pub fn name(self) -> &'static str {
        match self {
            Affinity::Excluded => "excluded",
            Affinity::Rare => "rare",
            Affinity::Neutral => "neutral",
            Affinity::Common => "common",
            Affinity::Related => "related",
        }
    }
}

/// One row of the table: a pair of room types, its affinity and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdjacencyPrior {
    /// The two room types (order does not matter).
    pub rooms: [RoomType; 2],
    /// How strongly they share doors.
    pub affinity: Affinity,
    /// Where it comes from, in a few words.
    pub note: &'static str,
}

macro_rules! adj {
    ($a:ident, $b:ident, $affinity:ident, $note:expr) => {
        AdjacencyPrior { rooms: [RoomType::$a, RoomType::$b], affinity: Affinity::$affinity, note: $note }
    };
}

/// The pairs that differ from [`Affinity::Neutral`]; every other pair is neutral.
pub const ADJACENCY: &[AdjacencyPrior] = &[
    // The public cluster.
    adj!(Kitchen, DiningRoom, Related, "food is carried from the kitchen to the table"),
    adj!(DiningRoom, LivingRoom, Related, "the open living-dining space of most plans"),
    adj!(Kitchen, LivingRoom, Common, "open-plan kitchens face the living room"),
    adj!(Kitchen, FamilyRoom, Common, "the family room is the kitchen's everyday living space"),
    adj!(DiningRoom, FamilyRoom, Common, "part of the same public cluster"),
    adj!(LivingRoom, FamilyRoom, Common, "part of the same public cluster"),
    adj!(Entryway, LivingRoom, Related, "the front door leads into the main living space"),
    adj!(Entryway, Hallway, Common, "the entry is where the circulation starts"),
    adj!(Entryway, Closet, Related, "the coat closet by the front door"),
    // The private cluster.
    adj!(Bedroom, Bathroom, Related, "the en-suite bathroom"),
    adj!(Bedroom, Closet, Related, "the walk-in closet"),
    adj!(Bedroom, Hallway, Common, "bedrooms are reached from a corridor"),
    adj!(Bathroom, Hallway, Common, "the shared bathroom opens onto the corridor"),
    adj!(Office, Hallway, Common, "the study off the corridor"),
    adj!(Closet, Hallway, Common, "the linen closet in the corridor"),
    adj!(Hallway, Hallway, Neutral, "corridors join where the plan makes them meet"),
    adj!(FamilyRoom, Hallway, Common, "the hallway joins the family room to the private rooms"),
    // Service rooms.
    adj!(LaundryRoom, Kitchen, Related, "laundry off the kitchen (shared plumbing)"),
    adj!(LaundryRoom, Hallway, Related, "or off the hallway near the bedrooms"),
    adj!(LaundryRoom, Entryway, Common, "the mudroom laundry by the side entrance"),
    adj!(LaundryRoom, Bathroom, Neutral, "shared plumbing, but rarely a shared door"),
    // Avoided pairs: hygiene and privacy.
    adj!(Kitchen, Bedroom, Excluded, "kitchens never open into bedrooms"),
    adj!(Kitchen, Bathroom, Excluded, "nor into bathrooms (building codes in many countries)"),
    adj!(DiningRoom, Bathroom, Excluded, "no toilet off the dining table"),
    adj!(Bathroom, Bathroom, Excluded, "bathrooms are entered from a room or corridor"),
    adj!(Bathroom, Office, Excluded, "private and work rooms are not chained"),
    adj!(Closet, Closet, Excluded, "a closet serves a room, not another closet"),
    adj!(LaundryRoom, Bedroom, Excluded, "service rooms are not entered through bedrooms"),
    adj!(LaundryRoom, LivingRoom, Excluded, "nor through the living room"),
    adj!(LaundryRoom, Office, Excluded, "nor through the office"),
    adj!(DiningRoom, Bedroom, Rare, "bedrooms stay out of the public cluster"),
    adj!(LivingRoom, Bedroom, Rare, "small flats only"),
    adj!(FamilyRoom, Bedroom, Rare, "bedrooms stay out of the public cluster"),
    adj!(Bedroom, Bedroom, Rare, "connecting bedrooms are uncommon"),
    adj!(Bedroom, Office, Rare, "a study off a bedroom is uncommon"),
    adj!(Bedroom, Entryway, Rare, "bedrooms are not at the front door"),
    adj!(LivingRoom, Bathroom, Rare, "the powder room is usually off a hallway"),
    adj!(FamilyRoom, Bathroom, Rare, "the powder room is usually off a hallway"),
    adj!(Entryway, Bathroom, Rare, "the powder room is usually off a hallway"),
    adj!(Closet, Bathroom, Rare, "linen closets open onto corridors"),
    adj!(Kitchen, Closet, Rare, "the pantry is its own small room here"),
    adj!(DiningRoom, Closet, Rare, "closets serve bedrooms and entries"),
    adj!(LivingRoom, Closet, Rare, "closets serve bedrooms and entries"),
    adj!(Kitchen, Office, Rare, "work rooms are away from the kitchen"),
    adj!(DiningRoom, LaundryRoom, Rare, "service rooms are off the kitchen"),
    adj!(FamilyRoom, LaundryRoom, Rare, "service rooms are off the kitchen"),
    adj!(LaundryRoom, Closet, Rare, "a closet serves a room"),
];

/// The affinity of a pair of room types (symmetric; pairs not in [`ADJACENCY`] are neutral).
pub fn affinity(a: RoomType, b: RoomType) -> Affinity {
    ADJACENCY.iter().find(|p| p.rooms == [a, b] || p.rooms == [b, a]).map_or(Affinity::Neutral, |p| p.affinity)
}

/// Rooms a person walks through to reach others. Bathrooms, closets and laundry rooms are entered from one room and
/// left the way they came: the generator makes them leaves of the door tree wherever the plan allows.
pub fn is_dead_end(room: RoomType) -> bool {
    matches!(room, RoomType::Bathroom | RoomType::Closet | RoomType::LaundryRoom)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_lists_each_pair_once() {
        for (i, a) in ADJACENCY.iter().enumerate() {
            for b in &ADJACENCY[i + 1..] {
                let same = a.rooms == b.rooms || a.rooms == [b.rooms[1], b.rooms[0]];
                assert!(!same, "{:?} listed twice", a.rooms);
            }
        }
    }

    #[test]
    fn affinity_is_symmetric_and_ordered() {
        for a in RoomType::ALL {
            for b in RoomType::ALL {
                assert_eq!(affinity(a, b), affinity(b, a));
            }
        }
        assert_eq!(affinity(RoomType::DiningRoom, RoomType::Kitchen), Affinity::Related);
        assert_eq!(affinity(RoomType::Bedroom, RoomType::Kitchen), Affinity::Excluded);
        assert_eq!(affinity(RoomType::Office, RoomType::LivingRoom), Affinity::Neutral);
        let odds: Vec<f64> =
            [Affinity::Excluded, Affinity::Rare, Affinity::Neutral, Affinity::Common, Affinity::Related]
                .map(Affinity::odds)
                .to_vec();
        assert!(odds.windows(2).all(|w| w[0] < w[1]), "{odds:?}");
    }
}
