//! Helpers shared by the integration tests (each test binary uses some of them).
#![allow(dead_code)]

use std::sync::OnceLock;

use sali_env::{House, World, WorldConfig, object_names};

#[allow(unused_imports)]
pub use sali_testkit::{shared as shared_file, shared_dir};

/// A small world, generated once per test binary.
pub fn small_config(seed: u64) -> WorldConfig {
    WorldConfig {
        seed,
        train_houses: 2,
        val_unseen_houses: 2,
        test_houses: 1,
        paths_per_house: 8,
        val_seen_paths_per_house: 3,
        reverie_per_house: 4,
        ..WorldConfig::default()
    }
}

/// The world of [`small_config`]`(7)`.
pub fn small_world() -> &'static World {
    static WORLD: OnceLock<World> = OnceLock::new();
    WORLD.get_or_init(|| World::generate(&small_config(7)).expect("small world"))
}

use sali_env::language::{object_words, room_words};
use sali_env::priors::RoomType;

/// Lower-cased words separated by single spaces, padded with a space each side (hyphens count as spaces).
fn normalise(text: &str) -> String {
    let words: Vec<String> =
        text.to_lowercase().split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).map(String::from).collect();
    format!(" {} ", words.join(" "))
}

/// The rooms (by type) and objects (by catalogue name) an instruction names, through every synonym of the
/// writer's tables, longest match first.
pub fn mentions(text: &str) -> (Vec<RoomType>, Vec<&'static str>) {
    let mut rest = normalise(text);
    let mut names: Vec<(String, Result<RoomType, &'static str>)> = Vec::new();
    for room in RoomType::ALL {
        assert!(!room_words(room).is_empty(), "no words for {room:?}");
        names.extend(room_words(room).iter().map(|w| (normalise(w), Ok(room))));
    }
    for object in object_names() {
        assert!(!object_words(object).is_empty(), "no words for {object}");
        names.extend(object_words(object).iter().map(|w| (normalise(w), Err(object))));
    }
    names.sort_by_key(|(n, _)| std::cmp::Reverse(n.len()));
    let (mut rooms, mut objects) = (Vec::new(), Vec::new());
    for (needle, what) in names {
        while let Some(i) = rest.find(&needle) {
            rest.replace_range(i..i + needle.len(), " ");
            match what {
                Ok(room) => rooms.push(room),
                Err(object) => objects.push(object),
            }
        }
    }
    (rooms, objects)
}

/// What an instruction names that is neither on the path nor within 3 m of it: a room type none of whose rooms holds
/// a path viewpoint or lies within 3 m of one, an object name no instance of which has its footprint within 3 m.
pub fn off_path(house: &House, positions: &[[f64; 3]], text: &str) -> Vec<String> {
    let near = |rect: &sali_env::Rect| positions.iter().any(|p| rect.distance_to([p[0], p[1]]) <= 3.0);
    let (rooms, objects) = mentions(text);
    let mut out = Vec::new();
    for room in rooms {
        if !house.rooms.iter().any(|r| r.room_type == room && near(&r.rect)) {
            out.push(format!("room {room:?}"));
        }
    }
    for object in objects {
        if !house.objects.iter().any(|o| o.name == object && near(&o.footprint())) {
            out.push(format!("object {object}"));
        }
    }
    out
}

/// Viewpoint positions of an episode's path.
pub fn path_positions(world: &World, scan: &str, path: &[String]) -> Vec<[f64; 3]> {
    let h = world.house(scan).expect("house of the episode");
    path.iter().map(|id| h.graph.viewpoints[h.graph.index_of(id).expect("viewpoint")].position).collect()
}
