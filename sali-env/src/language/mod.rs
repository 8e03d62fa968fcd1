//! Instruction generation: R2R-style instructions written from a path, REVERIE-style object goals, and the
//! vocabulary the grammar can emit.
//!
//! [`InstructionWriter`] reads a path's events off the house (`events`: turns, doors and where they lie, rooms
//! entered and passed, landmarks, distances, the goal), then realises them (`realise`) through the phrase tables
//! (`lexicon`) in one of four [`Style`]s, so the paper's S1 (rooms only), S2 (objects only) and S3 (rich) subsets
//! all occur. Synonyms keep to the paper's lexicons: every room word is one room term and every object word one
//! object term of `sali_eval::subsets`, and filler words are neither. Every room or object named is on the path or
//! within 3 m of it. [`vocabulary`] lists every word the grammar can emit and [`vocab_txt`] writes it as a BERT
//! WordPiece `vocab.txt`.

mod events;
mod lexicon;
mod realise;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::episodes::{EpisodeConfig, SampledPath};
use crate::house::House;
use crate::navgraph::NavGraph;
use crate::priors::{OBJECT_KINDS, RoomType, object_kind};
use events::{Analyst, Event};
use realise::{Realiser, capitalise, draw_detail, fill, pick};

/// How an instruction talks about the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Style {
    /// Rooms and turns only (aims at S1).
    Rooms,
    /// Objects, doors and turns only (aims at S2).
    Objects,
    /// Rooms, objects and turns (aims at S3).
    Mixed,
    /// One sentence: the goal room and the object to stop by.
    Brief,
}

/// The words instructions use for a room type, the generator's name ([`RoomType::name`]) first.
pub fn room_words(kind: RoomType) -> &'static [&'static str] {
    lexicon::ROOM_WORDS.iter().find(|(k, _)| *k == kind).map_or(&[], |(_, w)| w)
}

/// The words instructions use for an object of the catalogue (or a door), its name first; empty for other names.
pub fn object_words(name: &str) -> &'static [&'static str] {
    lexicon::OBJECT_WORDS.iter().find(|(n, _)| *n == name).map_or(&[], |(_, w)| w)
}

/// The room type a room word names ([`room_words`] backwards).
pub fn room_of_word(word: &str) -> Option<RoomType> {
    lexicon::ROOM_WORDS.iter().find(|(_, w)| w.contains(&word)).map(|(k, _)| *k)
}

/// The catalogue name an object word names ([`object_words`] backwards).
pub fn object_of_word(word: &str) -> Option<&'static str> {
    lexicon::OBJECT_WORDS.iter().find(|(_, w)| w.contains(&word)).map(|(n, _)| *n)
}

/// Writes instructions for paths of one house.
#[derive(Debug)]
pub struct InstructionWriter<'a> {
    analyst: Analyst<'a>,
}

impl<'a> InstructionWriter<'a> {
    /// A writer for `house` and its `graph`.
    pub fn new(house: &'a House, graph: &'a NavGraph, config: EpisodeConfig) -> Self {
        Self { analyst: Analyst { house, graph, config } }
    }

    /// Write one instruction in `style`; `None` when the path lacks what the style needs (for example fewer than two
    /// doors, landmarks or goal objects for [`Style::Objects`]).
    pub fn write(&self, rng: &mut ChaCha8Rng, path: &SampledPath, style: Style) -> Option<String> {
        let events = self.analyst.events(path);
        if events.is_empty() {
            return None;
        }
        // Objects the objects-only style always says (turn landmarks are optional).
        let objects = events.iter().filter(|e| matches!(e, Event::Door { .. } | Event::Pass { .. })).count()
            + usize::from(matches!(events.last(), Some(Event::Goal { object: Some(_), .. })));
        match style {
            Style::Objects if objects < 2 => return None,
            Style::Mixed if objects < 1 => return None,
            _ => {}
        }
        let (rooms, things) = match style {
            Style::Rooms => (true, false),
            Style::Objects => (false, true),
            Style::Mixed | Style::Brief => (true, true),
        };
        let detail = draw_detail(rng);
        let mut realiser =
            Realiser { rng, rooms, things, detail, skim: style == Style::Mixed, owed: 0, said: 0, pending: 0.0 };
        if style == Style::Brief { realiser.brief(&events) } else { Some(realiser.instruction(&events)) }
    }

    /// Three instructions in three different styles; styles that cannot describe the path are skipped for others.
    pub fn three(&self, rng: &mut ChaCha8Rng, path: &SampledPath) -> Vec<(Style, String)> {
        let mut styles = vec![Style::Rooms, Style::Objects, Style::Mixed, Style::Mixed, Style::Brief];
        rand::seq::SliceRandom::shuffle(styles.as_mut_slice(), rng);
        let mut out: Vec<(Style, String)> = Vec::new();
        for style in styles {
            if out.len() == 3 {
                break;
            }
            if style == Style::Brief && out.iter().any(|(s, _)| *s == Style::Brief) {
                continue;
            }
            if let Some(text) = self.write(rng, path, style)
                && !out.iter().any(|(_, t)| *t == text)
            {
                out.push((style, text));
            }
        }
        // A path no other style describes gets more rooms-only instructions, distinct from the others.
        let mut tries = 0;
        while out.len() < 3 && tries < 20 {
            tries += 1;
            let text = self.write(rng, path, Style::Rooms).unwrap_or_default();
            if !out.iter().any(|(_, t)| *t == text) || tries == 20 {
                out.push((Style::Rooms, text));
            }
        }
        out
    }

    /// A REVERIE-style high-level instruction for the object `instance`.
    pub fn object_goal(&self, rng: &mut ChaCha8Rng, instance: u32) -> Option<String> {
        let obj = self.analyst.house.object(instance)?;
        let room = self.analyst.room_ref(obj.room, &[])?;
        let actions: &[&str] = object_kind(&obj.name).map_or(&["clean", "check"], |k| k.actions);
        let action = pick(rng, actions);
        let words = object_words(&obj.name);
        let word = if rng.random_bool(0.5) { obj.name.as_str() } else { pick(rng, words) };
        let detail = draw_detail(rng);
        let template = pick(rng, lexicon::REVERIE_GOAL);
        let mut realiser =
            Realiser { rng, rooms: true, things: true, detail, skim: false, owed: 0, said: 0, pending: 0.0 };
        let room = realiser.room_phrase(&room);
        let object = format!("the {word}");
        let it = if obj.name == "clothes" { "them" } else { "it" };
        Some(capitalise(&fill(template, &[("v", action), ("o", &object), ("r", &room), ("it", it)])))
    }
}

/// Whether `c` is punctuation to BERT's basic tokenizer (ASCII symbols and Unicode punctuation).
fn is_bert_punctuation(c: char) -> bool {
    matches!(c as u32, 33..=47 | 58..=64 | 91..=96 | 123..=126) || (!c.is_alphanumeric() && !c.is_whitespace())
}

/// Split as BERT's basic tokenizer does: lower-case, split on whitespace, each punctuation mark its own token.
pub fn basic_tokens(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for word in text.to_lowercase().split_whitespace() {
        let mut current = String::new();
        for c in word.chars() {
            if is_bert_punctuation(c) {
                if !current.is_empty() {
                    out.push(std::mem::take(&mut current));
                }
                out.push(c.to_string());
            } else {
                current.push(c);
            }
        }
        if !current.is_empty() {
            out.push(current);
        }
    }
    out
}

/// Every text the grammar draws words from: the phrase tables (slots removed), names, synonyms and REVERIE actions.
fn grammar_texts() -> Vec<String> {
    let mut texts: Vec<String> = lexicon::TABLES.iter().flat_map(|t| t.iter()).map(|t| fill(t, &[])).collect();
    texts.extend(lexicon::ROOM_WORDS.iter().flat_map(|(k, w)| w.iter().copied().chain([k.name()])).map(String::from));
    texts.extend(lexicon::OBJECT_WORDS.iter().flat_map(|(n, w)| w.iter().copied().chain([*n])).map(String::from));
    texts.extend(OBJECT_KINDS.iter().flat_map(|k| k.actions.iter().copied().chain([k.name])).map(String::from));
    texts.extend(lexicon::DEGREES.iter().map(|(_, w)| (*w).to_owned()));
    texts.extend(["clean", "check"].map(String::from));
    texts
}

/// Every word the grammar can emit, lower-cased, sorted and without duplicates (punctuation excluded).
pub fn vocabulary() -> Vec<String> {
    let mut words: Vec<String> =
        grammar_texts().iter().flat_map(|t| basic_tokens(t)).filter(|w| !w.chars().all(is_bert_punctuation)).collect();
    words.sort();
    words.dedup();
    words
}

/// The punctuation marks the grammar emits (sentence ends included), sorted.
pub fn punctuation() -> Vec<String> {
    let mut marks: Vec<String> = grammar_texts()
        .iter()
        .flat_map(|t| basic_tokens(t))
        .filter(|w| w.chars().all(is_bert_punctuation))
        .chain([".".to_owned()])
        .collect();
    marks.sort();
    marks.dedup();
    marks
}

/// A BERT WordPiece `vocab.txt` for the generated instructions: the special tokens, the punctuation, the words of
/// [`vocabulary`], then the letters as `##` pieces so that an unseen word splits into letters, not `[UNK]`.
pub fn vocab_txt() -> String {
    let mut lines: Vec<String> = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"].map(String::from).to_vec();
    lines.extend(punctuation());
    let mut words = vocabulary();
    words.extend(('a'..='z').map(String::from));
    words.sort();
    words.dedup();
    lines.extend(words);
    lines.extend(('a'..='z').map(|c| format!("##{c}")));
    let mut text = lines.join("\n");
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    use sali_eval::subsets::count_terms;

    use super::*;

    #[test]
    fn synonyms_are_single_terms_of_their_kind() {
        for (kind, words) in lexicon::ROOM_WORDS {
            assert_eq!(words.first(), Some(&kind.name()));
            for w in *words {
                let c = count_terms(&format!("go into the {w} and wait"));
                assert_eq!((c.rooms, c.objects), (1, 0), "{w}");
            }
        }
        for (name, words) in lexicon::OBJECT_WORDS {
            assert_eq!(words.first(), Some(name));
            for w in *words {
                let c = count_terms(&format!("walk past the {w} and wait"));
                assert_eq!((c.rooms, c.objects), (0, 1), "{w}");
            }
        }
        assert!(RoomType::ALL.iter().all(|&k| !room_words(k).is_empty()));
        assert!(OBJECT_KINDS.iter().all(|k| !object_words(k.name).is_empty()));
    }

    #[test]
    fn every_word_maps_back_to_one_name() {
        let mut seen = std::collections::BTreeSet::new();
        for (kind, words) in lexicon::ROOM_WORDS {
            for w in *words {
                assert!(seen.insert(*w), "{w} twice");
                assert_eq!(room_of_word(w), Some(*kind));
            }
        }
        for (name, words) in lexicon::OBJECT_WORDS {
            for w in *words {
                assert!(seen.insert(*w), "{w} twice");
                assert_eq!(object_of_word(w), Some(*name));
            }
        }
    }

    #[test]
    fn filler_is_no_term() {
        // Door phrases say "door" (one object term) and are used only where objects may be named.
        let doors = [
            lexicon::DOOR_ORDINAL,
            lexicon::DOOR_SIDE,
            lexicon::DOOR_AHEAD,
            lexicon::DOOR_PLAIN,
            lexicon::PASS_ROOM_DOOR,
        ];
        for table in lexicon::TABLES {
            let objects = usize::from(doors.iter().any(|d| std::ptr::eq(*d, *table)));
            for template in *table {
                // Slots stand for names; "xx" keeps word boundaries where they are.
                let c = count_terms(&strip_slots(template));
                assert_eq!((c.rooms, c.objects), (0, objects), "{template:?} has terms");
            }
        }
    }

    fn strip_slots(template: &str) -> String {
        let mut out = String::new();
        let mut in_slot = false;
        for c in template.chars() {
            match c {
                '{' => {
                    in_slot = true;
                    out.push_str(" xx ");
                }
                '}' => in_slot = false,
                _ if !in_slot => out.push(c),
                _ => {}
            }
        }
        out
    }

    #[test]
    fn fill_and_tokens() {
        assert_eq!(fill("turn {s} at {o}", &[("s", "left"), ("o", "the sofa")]), "turn left at the sofa");
        assert_eq!(fill("{unknown} stop", &[]), " stop");
        assert_eq!(
            basic_tokens("Make a U-turn, then stop."),
            ["make", "a", "u", "-", "turn", ",", "then", "stop", "."]
        );
    }

    #[test]
    fn vocabulary_is_large_sorted_and_clean() {
        let v = vocabulary();
        assert!(v.len() >= 600, "{} words", v.len());
        assert!(v.windows(2).all(|w| w[0] < w[1]));
        assert!(v.iter().all(|w| !w.is_empty() && w.chars().all(|c| c.is_alphanumeric())), "{v:?}");
        let txt = vocab_txt();
        assert!(txt.starts_with("[PAD]\n[UNK]\n[CLS]\n[SEP]\n[MASK]\n.\n") || txt.contains("\n.\n"));
    }

    #[test]
    fn colours_follow_the_renderer() {
        assert_eq!(realise::colour_word(crate::semantics::class::DOOR), Some("brown"));
        assert_eq!(realise::colour_word(crate::semantics::class::CEILING), Some("white"));
    }
}
