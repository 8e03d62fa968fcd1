//! The written world against `sali-eval` and the real files' schemas; episodes against their houses.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use sali_env::priors::RoomType;
use sali_env::{Split, Style, World, object_names};
use sali_eval::subsets::{Subset, classify};
use sali_eval::{
    Annotations, Connectivity, EvalConfig, Evaluator, ObjectVisibility, Protocol, Submission, SubmissionItem,
};
use serde_json::Value;

fn written() -> &'static tempfile::TempDir {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        common::small_world().write(dir.path()).unwrap();
        dir
    })
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.insert(path.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&path).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_seed_writes_the_same_bytes() {
    let other = tempfile::tempdir().unwrap();
    World::generate(&common::small_config(7)).unwrap().write(other.path()).unwrap();
    let (a, b) = (files(written().path()), files(other.path()));
    assert!(a.len() >= 5 * 2 + 10, "{} files", a.len());
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(bytes == &b[name], "{name} differs between two runs with the same seed");
    }
    let third = tempfile::tempdir().unwrap();
    World::generate(&common::small_config(8)).unwrap().write(third.path()).unwrap();
    assert_ne!(files(third.path()).get("connectivity/scans.txt"), a.get("connectivity/scans.txt"));
}

fn follow_annotations(annotations: &Annotations, with_objects: bool) -> Submission {
    let items: Vec<SubmissionItem> = annotations
        .official_ids()
        .iter()
        .filter_map(|id| annotations.get(id))
        .map(|gt| SubmissionItem {
            instr_id: gt.instr_id.to_string(),
            trajectory: gt.path.iter().map(|vp| (vp.to_string(), 0.0, 0.0)).collect(),
            pred_obj_id: if with_objects { gt.obj_id.as_ref().and_then(|o| o.parse().ok()) } else { None },
        })
        .collect();
    Submission { predictions: items.iter().map(Into::into).collect() }
}

#[test]
fn sali_eval_scores_the_annotated_paths_perfectly() {
    let dir = written().path();
    for split in ["train", "val_seen", "val_unseen"] {
        let r2r = Annotations::load_r2r(&[&dir.join(format!("r2r/R2R_{split}.json"))]).unwrap();
        assert!(!r2r.official_ids().is_empty(), "{split} is empty");
        let connectivity = Connectivity::load(&dir.join("connectivity"), &r2r.scans()).unwrap();
        let submission = follow_annotations(&r2r, false);
        for protocol in [Protocol::Official, Protocol::Duet] {
            let config = EvalConfig { protocol, allow_jumps: false };
            let report = Evaluator::new(&connectivity, &r2r, None).evaluate(&submission, &config).unwrap();
            assert_eq!((report.summary.sr, report.summary.spl), (1.0, 1.0), "R2R {split} {protocol:?}");
            assert!(report.summary.tl > 4.0, "R2R {split}: TL {}", report.summary.tl);
        }

        let reverie = Annotations::load_reverie(&[&dir.join(format!("reverie/REVERIE_{split}.json"))]).unwrap();
        assert!(!reverie.official_ids().is_empty(), "REVERIE {split} is empty");
        let visibility = ObjectVisibility::load(&dir.join("reverie/BBoxes.json")).unwrap();
        let connectivity = Connectivity::load(&dir.join("connectivity"), &reverie.scans()).unwrap();
        let submission = follow_annotations(&reverie, true);
        for protocol in [Protocol::Official, Protocol::Duet] {
            let config = EvalConfig { protocol, allow_jumps: false };
            let report =
                Evaluator::new(&connectivity, &reverie, Some(&visibility)).evaluate(&submission, &config).unwrap();
            assert_eq!((report.summary.sr, report.summary.spl), (1.0, 1.0), "REVERIE {split} {protocol:?}");
            assert_eq!(report.summary.rgs, Some(1.0), "REVERIE {split} {protocol:?}");
        }
    }
}

/// The JSON type of every key, recursively through the first element of arrays.
fn shape(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(m.iter().map(|(k, v)| (k.clone(), shape(v))).collect()),
        Value::Array(a) => Value::Array(a.first().map(shape).into_iter().collect()),
        Value::Number(n) if n.is_f64() => Value::String("number".into()),
        Value::Number(_) => Value::String("number".into()),
        Value::String(_) => Value::String("string".into()),
        Value::Bool(_) => Value::String("bool".into()),
        Value::Null => Value::Null,
    }
}

fn first_shape(path: &Path) -> Value {
    let v: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    match &v {
        Value::Array(a) => shape(&a[0]),
        Value::Object(m) => {
            // BBoxes.json: the shape of one non-empty viewpoint entry's first object.
            let entry = m.values().find_map(|e| e.as_object().and_then(|o| o.values().next())).unwrap();
            shape(entry)
        }
        other => shape(other),
    }
}

#[test]
fn files_have_the_real_files_keys_and_types() {
    let dir = written().path();
    let pairs = [
        ("r2r/R2R_val_unseen.json", "data/r2r/R2R_val_unseen.json"),
        ("r2r/R2R_train.json", "data/r2r/R2R_train.json"),
        ("r2r/R2R_test.json", "data/r2r/R2R_test.json"),
        ("reverie/REVERIE_val_unseen.json", "data/reverie/REVERIE_val_unseen.json"),
        ("reverie/REVERIE_test.json", "data/reverie/REVERIE_test.json"),
        ("reverie/BBoxes.json", "data/reverie/BBoxes.json"),
    ];
    for (ours, real) in pairs {
        let Some(real_path) = common::shared_file(real) else { return };
        let mut expected = first_shape(&real_path);
        // Released REVERIE v1 items carry an `ix` index; DUET never reads it and we do not write it.
        if let Value::Object(m) = &mut expected {
            m.remove("ix");
        }
        assert_eq!(first_shape(&dir.join(ours)), expected, "{ours} vs {real}");
    }
    let scan = &common::small_world().houses[0].house.scan;
    let Some(real) = common::shared_file("data/matterport/connectivity/17DRP5sb8fy_connectivity.json") else { return };
    assert_eq!(first_shape(&dir.join(format!("connectivity/{scan}_connectivity.json"))), first_shape(&real));
    let scans = std::fs::read_to_string(dir.join("connectivity/scans.txt")).unwrap();
    assert_eq!(scans.lines().count(), common::small_world().houses.len());
}

#[test]
fn instructions_name_only_what_is_on_or_beside_the_path() {
    let world = common::small_world();
    let mut checked = 0;
    let mut named = 0;
    for split in [Split::Train, Split::ValSeen, Split::ValUnseen] {
        for ep in &world.r2r[&split] {
            let h = world.house(&ep.scan).unwrap();
            let positions = common::path_positions(world, &ep.scan, &ep.path);
            assert_eq!(ep.instructions.len(), 3);
            for text in &ep.instructions {
                let off = common::off_path(&h.house, &positions, text);
                assert!(off.is_empty(), "path {} names {off:?} off the path: {text}", ep.path_id);
                let (rooms, objects) = common::mentions(text);
                named += rooms.len() + objects.len();
                checked += 1;
            }
        }
    }
    assert!(checked > 50, "{checked} instructions checked");
    assert!(named > 2 * checked, "only {named} names recognised in {checked} instructions");
}

#[test]
fn the_path_check_catches_a_far_room_or_object() {
    let world = common::small_world();
    let (mut rooms, mut objects) = (0, 0);
    for ep in &world.r2r[&Split::Train] {
        let h = world.house(&ep.scan).unwrap();
        let positions = common::path_positions(world, &ep.scan, &ep.path);
        let far = |rect: &sali_env::Rect| positions.iter().all(|p| rect.distance_to([p[0], p[1]]) > 10.0);
        // A room type absent from the house or 10 m away from the path, said through each of its synonyms.
        if let Some(room) =
            RoomType::ALL.into_iter().find(|&t| h.house.rooms.iter().filter(|r| r.room_type == t).all(|r| far(&r.rect)))
        {
            for word in sali_env::language::room_words(room) {
                let text = format!("{} and stop in the {word}.", ep.instructions[0].trim_end_matches('.'));
                assert!(!common::off_path(&h.house, &positions, &text).is_empty(), "{word} far away passes: {text}");
            }
            rooms += 1;
        }
        if let Some(object) = object_names()
            .into_iter()
            .find(|&n| h.house.objects.iter().filter(|o| o.name == n).all(|o| far(&o.footprint())))
        {
            for word in sali_env::language::object_words(object) {
                let text = format!("Walk past the {word}. {}", ep.instructions[1]);
                assert!(!common::off_path(&h.house, &positions, &text).is_empty(), "{word} far away passes: {text}");
            }
            objects += 1;
        }
    }
    assert!(rooms > 0 && objects > 0, "no far room ({rooms}) or object ({objects}) to test with");
}

#[test]
fn all_three_subsets_occur_and_styles_match_them() {
    let world = common::small_world();
    let mut counts: std::collections::HashMap<Subset, usize> = std::collections::HashMap::new();
    let mut words = 0usize;
    let mut n = 0usize;
    for ep in world.r2r.values().flatten() {
        for (k, text) in ep.instructions.iter().enumerate() {
            let subsets = classify(text);
            for s in &subsets {
                *counts.entry(*s).or_default() += 1;
            }
            match world.styles[&format!("{}_{k}", ep.path_id)] {
                Style::Objects => assert!(subsets.contains(&Subset::S2), "objects style not S2: {text}"),
                Style::Rooms => {
                    assert_eq!(sali_eval::subsets::count_terms(text).objects, 0, "rooms style names an object: {text}")
                }
                _ => {}
            }
            words += text.split_whitespace().count();
            n += 1;
        }
    }
    for s in Subset::ALL {
        assert!(counts.get(&s).copied().unwrap_or(0) > 0, "no instruction in {s}: {counts:?}");
    }
    let mean = words as f64 / n as f64;
    assert!((18.0..40.0).contains(&mean), "mean instruction length {mean}");
}

#[test]
fn splits_use_the_right_houses() {
    let world = common::small_world();
    let split_of = |scan: &str| world.house(scan).unwrap().split;
    for ep in &world.r2r[&Split::ValSeen] {
        assert_eq!(split_of(&ep.scan), Split::Train);
        let train_pairs: Vec<(&String, &String)> = world.r2r[&Split::Train]
            .iter()
            .filter(|t| t.scan == ep.scan)
            .map(|t| (&t.path[0], t.path.last().unwrap()))
            .collect();
        assert!(!train_pairs.contains(&(&ep.path[0], ep.path.last().unwrap())), "val_seen repeats a train path");
    }
    for ep in &world.r2r[&Split::ValUnseen] {
        assert_eq!(split_of(&ep.scan), Split::ValUnseen);
    }
    let test: Vec<Value> =
        serde_json::from_slice(&std::fs::read(written().path().join("r2r/R2R_test.json")).unwrap()).unwrap();
    assert!(test.iter().all(|e| e["path"].as_array().unwrap().len() == 1 && e.get("distance").is_none()));
    for ep in world.r2r.values().flatten() {
        assert!((5..=7).contains(&ep.path.len()), "path of {} viewpoints", ep.path.len());
    }
}

#[test]
fn committed_fixture_world_regenerates_byte_for_byte() {
    let fixture = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/world"));
    let manifest = sali_env::WorldManifest::load(&fixture.join("world.json")).unwrap();
    let out = tempfile::tempdir().unwrap();
    World::generate(&manifest.config()).unwrap().write(out.path()).unwrap();
    let (ours, committed) = (files(out.path()), files(fixture));
    for (name, bytes) in &ours {
        assert!(committed.get(name) == Some(bytes), "fixtures/world/{name} is stale: regenerate it (see its README)");
    }
    // The README is the only committed file the generator does not write.
    assert_eq!(committed.len(), ours.len() + 1, "unexpected files in fixtures/world");
}

#[test]
fn bboxes_list_near_objects_with_consistent_boxes() {
    let world = common::small_world();
    let mut listed = 0;
    for h in &world.houses {
        for vp in &h.graph.viewpoints {
            let objects = &world.bboxes[&format!("{}_{}", h.house.scan, vp.id)];
            for (id, o) in objects {
                let obj = h.house.object(id.parse().unwrap()).unwrap();
                assert_eq!(o.name, obj.name);
                assert!(
                    obj.distance_to(vp.position) < 3.0,
                    "{} listed from {:.2} m",
                    o.name,
                    obj.distance_to(vp.position)
                );
                assert_eq!(o.visible_pos.len(), o.bbox2d.len());
                assert!(o.visible_pos.windows(2).all(|w| w[0] < w[1]) && o.visible_pos.iter().all(|&v| v < 36));
                for [x, y, w, hgt] in &o.bbox2d {
                    assert!(
                        *x >= 0 && *y >= 0 && *w > 0 && *hgt > 0 && x + w <= 640 && y + hgt <= 480,
                        "box {x} {y} {w} {hgt}"
                    );
                }
                listed += 1;
            }
        }
    }
    assert!(listed > 100, "only {listed} visible objects listed");
}

#[test]
fn empty_or_impossible_worlds_are_refused() {
    use sali_env::EnvError;
    use sali_env::WorldConfig;
    let nothing = WorldConfig { train_houses: 0, val_unseen_houses: 0, test_houses: 0, ..common::small_config(1) };
    let err = World::generate(&nothing).unwrap_err();
    assert!(matches!(&err, EnvError::InvalidConfig { message } if message.contains("0 houses")), "{err}");
    let no_paths = WorldConfig { paths_per_house: 0, ..common::small_config(1) };
    assert!(matches!(World::generate(&no_paths), Err(EnvError::InvalidConfig { .. })));
    let mut backwards = common::small_config(1);
    backwards.episodes.hops = [6, 4];
    assert!(matches!(World::generate(&backwards), Err(EnvError::InvalidConfig { .. })));
    // Paths of 30+ hops do not fit in a small house: every attempt fails and the error says why.
    let mut long = WorldConfig { train_houses: 1, val_unseen_houses: 0, test_houses: 0, ..common::small_config(1) };
    long.episodes.hops = [30, 35];
    let err = World::generate(&long).unwrap_err();
    assert!(matches!(&err, EnvError::Generation { message, .. } if message.contains("30–35 hops")), "{err}");
}

#[test]
fn presets_round_trip_through_the_manifest() {
    use sali_env::{Preset, WorldConfig, WorldManifest};
    for preset in Preset::ALL {
        let config = WorldConfig { seed: 5, ..WorldConfig::preset(preset) };
        assert_eq!(WorldManifest::of(&config).config(), config);
        assert_eq!(preset.name().parse::<Preset>().unwrap(), preset);
    }
    assert!("huge".parse::<Preset>().is_err());
    let big = WorldConfig::preset(Preset::Matterport);
    assert!(big.train_houses >= 100 && big.train_houses * big.paths_per_house * 3 >= 5000);
    // A manifest written before presets existed reads as small.
    let old: WorldManifest = serde_json::from_str(
        r#"{"seed": 1, "train_houses": 2, "val_unseen_houses": 1, "test_houses": 1, "paths_per_house": 3,
            "val_seen_paths_per_house": 1, "reverie_per_house": 1}"#,
    )
    .unwrap();
    assert_eq!(old.preset, Preset::Small);
}

/// What sali-env's wrapper adds to `sali_io::write_atomically` (tested there): the directory is created, and a
/// failure is an `EnvError` naming the file, with the previous file left whole.
#[test]
fn writes_create_their_directory_and_failures_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("new/sub/out.bin");
    sali_env::write_atomically(&path, |w| w.write_all(b"previous")).unwrap();
    let err = sali_env::write_atomically(&path, |w| {
        w.write_all(b"half of the new")?;
        Err(std::io::Error::other("disk full"))
    })
    .unwrap_err();
    assert!(err.to_string().contains("out.bin") && err.to_string().contains("disk full"), "{err}");
    assert_eq!(std::fs::read(&path).unwrap(), b"previous");
}

/// The evaluation server's REVERIE test goals carry the released episodes' ids (path ids), so a submission's
/// instruction ids `{id}_{k}` find their goals; the goals keep the object the release hides.
#[test]
fn reverie_test_goals_are_keyed_like_the_released_episodes() {
    let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world");
    let read =
        |p: &str| -> Vec<Value> { serde_json::from_slice(&std::fs::read(world.join(p)).expect(p)).expect("JSON list") };
    let (released, goals) = (read("reverie/REVERIE_test.json"), read("test_goals/REVERIE_test.json"));
    assert!(!released.is_empty());
    assert_eq!(released.len(), goals.len());
    for (r, g) in released.iter().zip(&goals) {
        assert_eq!(r["id"], g["id"]);
        assert!(r.get("objId").is_none(), "the release hides the object");
        assert!(g["objId"].is_u64(), "the goal copy keeps it");
        assert_eq!(g["id"].as_str(), Some(g["path_id"].to_string().as_str()));
    }
}
