//! The mpcat40 semantic classes (Matterport3D's 40-category label set) and their display colours.

/// Number of mpcat40 ids including `void` (0) and `unlabeled` (41).
pub const NUM_CLASSES: usize = 42;

/// mpcat40 class names by id (`mpcat40.tsv` of the Matterport3D release).
pub const MPCAT40_NAMES: [&str; NUM_CLASSES] = [
    "void",
    "wall",
    "floor",
    "chair",
    "door",
    "table",
    "picture",
    "cabinet",
    "cushion",
    "window",
    "sofa",
    "bed",
    "curtain",
    "chest_of_drawers",
    "plant",
    "sink",
    "stairs",
    "ceiling",
    "toilet",
    "stool",
    "towel",
    "mirror",
    "tv_monitor",
    "shower",
    "column",
    "bathtub",
    "counter",
    "fireplace",
    "lighting",
    "beam",
    "railing",
    "shelving",
    "blinds",
    "gym_equipment",
    "seating",
    "board_panel",
    "furniture",
    "appliances",
    "clothes",
    "objects",
    "misc",
    "unlabeled",
];

/// Ids used by the world's structure.
pub mod class {
    /// No return.
    pub const VOID: u8 = 0;
    /// Walls and door lintels.
    pub const WALL: u8 = 1;
    /// Floors.
    pub const FLOOR: u8 = 2;
    /// Door frames.
    pub const DOOR: u8 = 4;
    /// Windows.
    pub const WINDOW: u8 = 9;
    /// Ceilings.
    pub const CEILING: u8 = 17;
}

/// The mpcat40 id of a class name, if it is one.
pub fn class_id(name: &str) -> Option<u8> {
    MPCAT40_NAMES.iter().position(|n| *n == name).map(|i| i as u8)
}

/// A fixed, distinct display colour per class (the base albedo of the renderer; void is black).
pub fn class_colour(id: u8) -> [u8; 3] {
    match id {
        class::VOID => [0, 0, 0],
        class::WALL => [200, 196, 186],
        class::FLOOR => [150, 110, 74],
        class::CEILING => [236, 236, 232],
        class::DOOR => [120, 84, 52],
        class::WINDOW => [170, 205, 235],
        _ => {
            // Golden-ratio hue walk: neighbouring ids get far-apart hues.
            let hue = (f32::from(id) * 0.618_034).fract();
            hsv_to_rgb(hue, 0.55, 0.78)
        }
    }
}

/// HSV (each in [0, 1]) to 8-bit RGB: the palettes of the project's pictures.
pub fn hsv_to_rgb(h: f32, s: f32, v: f32) -> [u8; 3] {
    let i = (h * 6.0).floor();
    let f = h * 6.0 - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - f * s), v * (1.0 - (1.0 - f) * s));
    let (r, g, b) = match i as i32 % 6 {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_ids_round_trip() {
        assert_eq!(class_id("wall"), Some(class::WALL));
        assert_eq!(class_id("floor"), Some(class::FLOOR));
        assert_eq!(class_id("ceiling"), Some(class::CEILING));
        assert_eq!(class_id("door"), Some(class::DOOR));
        assert_eq!(class_id("window"), Some(class::WINDOW));
        assert_eq!(class_id("misc"), Some(40));
        assert_eq!(class_id("sofa?"), None);
    }

    #[test]
    fn colours_are_distinct() {
        let mut colours: Vec<[u8; 3]> = (0..NUM_CLASSES as u8).map(class_colour).collect();
        colours.sort_unstable();
        colours.dedup();
        assert_eq!(colours.len(), NUM_CLASSES);
    }
}
