//! The instruction writer over a generated world: styles keep to their terms, every word is in the vocabulary, the
//! committed `vocab.txt` is current, and instructions in every style name only what is on or beside the path.

mod common;

use std::collections::BTreeSet;
use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sali_env::language::{basic_tokens, punctuation, vocab_txt, vocabulary};
use sali_env::{EpisodeConfig, InstructionWriter, SampledPath, Style};
use sali_eval::subsets::count_terms;

/// Every R2R path of the small world with many instructions per style written for it (several seeds).
fn written() -> Vec<(String, Vec<[f64; 3]>, Style, String)> {
    let world = common::small_world();
    let mut out = Vec::new();
    for ep in world.r2r.values().flatten() {
        let h = world.house(&ep.scan).unwrap();
        let nodes: Vec<usize> = ep.path.iter().map(|id| h.graph.index_of(id).unwrap()).collect();
        let path = SampledPath { nodes, length: ep.distance.unwrap_or(0.0), heading: ep.heading };
        let writer = InstructionWriter::new(&h.house, &h.graph, EpisodeConfig::default());
        let positions = common::path_positions(world, &ep.scan, &ep.path);
        for seed in 0..6 {
            let mut rng = ChaCha8Rng::seed_from_u64(ep.path_id * 31 + seed);
            for style in [Style::Rooms, Style::Objects, Style::Mixed, Style::Brief] {
                if let Some(text) = writer.write(&mut rng, &path, style) {
                    out.push((ep.scan.clone(), positions.clone(), style, text));
                }
            }
        }
    }
    out
}

#[test]
fn rooms_style_names_no_object_and_objects_style_no_room() {
    let all = written();
    let (mut rooms, mut objects) = (0, 0);
    for (_, _, style, text) in &all {
        let c = count_terms(text);
        match style {
            Style::Rooms => {
                assert_eq!(c.objects, 0, "rooms style names an object: {text}");
                assert!(c.rooms >= 1, "rooms style names no room: {text}");
                rooms += 1;
            }
            Style::Objects => {
                assert_eq!(c.rooms, 0, "objects style names a room: {text}");
                assert!(c.objects >= 2, "objects style is not S2: {text}");
                objects += 1;
            }
            _ => {}
        }
    }
    assert!(rooms > 100 && objects > 50, "{rooms} rooms-style, {objects} objects-style instructions");
}

#[test]
fn every_style_names_only_what_is_on_or_beside_the_path() {
    let world = common::small_world();
    for (scan, positions, style, text) in written() {
        let house = &world.house(&scan).unwrap().house;
        let off = common::off_path(house, &positions, &text);
        assert!(off.is_empty(), "{style:?} names {off:?} off the path: {text}");
    }
}

#[test]
fn every_emitted_word_is_in_the_vocabulary() {
    let vocabulary: BTreeSet<String> = vocabulary().into_iter().chain(punctuation()).collect();
    let world = common::small_world();
    let texts = world
        .r2r
        .values()
        .flatten()
        .flat_map(|e| e.instructions.clone())
        .chain(world.reverie.values().flatten().flat_map(|e| e.instructions.clone()))
        .chain(written().into_iter().map(|w| w.3));
    let mut n = 0;
    for text in texts {
        for token in basic_tokens(&text) {
            assert!(vocabulary.contains(&token), "{token:?} is not in the vocabulary: {text}");
        }
        n += 1;
    }
    assert!(n > 500, "{n} instructions");
}

#[test]
fn committed_vocab_txt_is_current() {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/vocab.txt"));
    let committed = std::fs::read_to_string(path).unwrap_or_default();
    assert!(committed == vocab_txt(), "fixtures/vocab.txt is stale: regenerate it with `cargo xtask gen-vocab`");
    let lines: Vec<&str> = committed.lines().collect();
    assert_eq!(lines[..5], ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"]);
    assert_eq!(lines.iter().collect::<BTreeSet<_>>().len(), lines.len(), "duplicate tokens");
}

#[test]
fn three_instructions_of_a_path_differ() {
    for ep in common::small_world().r2r.values().flatten() {
        let distinct: BTreeSet<&String> = ep.instructions.iter().collect();
        assert_eq!(distinct.len(), 3, "{:?}", ep.instructions);
    }
}
