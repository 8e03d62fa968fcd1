//! Sentence building: events become clauses through the phrase tables, clauses become sentences with varied shapes
//! ("once you …, …", "… and then …", "Next, …", "Finally, …"), and an instruction gets its opener, politeness and
//! closing remark. Every word comes from [`super::lexicon`]; every choice from the caller's rng.

use rand::seq::IndexedRandom;
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;

use super::events::{DoorPlace, Event, ObjRef, RoomRef, Size, Turn};
use super::lexicon as lx;
use super::{object_words, room_words};
use crate::priors::{Placement, RoomType, object_kind};
use crate::semantics::class_colour;
use sali_eval::subsets::count_terms;

/// Fill the `{slot}`s of `template` from `slots`; an unknown slot is left empty.
pub(crate) fn fill(template: &str, slots: &[(&str, &str)]) -> String {
    let mut out = String::with_capacity(template.len() + 32);
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let Some(close) = rest[open..].find('}') else {
            out.push_str(&rest[open..]);
            return out;
        };
        let key = &rest[open + 1..open + close];
        if let Some((_, v)) = slots.iter().find(|(k, _)| *k == key) {
            out.push_str(v);
        }
        rest = &rest[open + close + 1..];
    }
    out.push_str(rest);
    out
}

pub(crate) fn pick<'s>(rng: &mut ChaCha8Rng, options: &[&'s str]) -> &'s str {
    options.choose(rng).copied().unwrap_or("")
}

pub(crate) fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

/// The colour name of an object class as the renderer paints it (its albedo is the class colour, slightly tinted
/// per instance), by hue; `None` when the hue sits near a boundary between names.
pub(crate) fn colour_word(category: u8) -> Option<&'static str> {
    let [r, g, b] = class_colour(category).map(|c| f64::from(c) / 255.0);
    let (max, min) = (r.max(g).max(b), r.min(g).min(b));
    let chroma = max - min;
    if chroma < 0.12 {
        return Some(if max > 0.8 { "white" } else { "grey" });
    }
    let hue = if max == r {
        60.0 * ((g - b) / chroma).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / chroma + 2.0)
    } else {
        60.0 * ((r - g) / chroma + 4.0)
    };
    // Names own the middle of their hue band; within 6° of a boundary the tint could tip it either way.
    const BANDS: &[(f64, f64, &str)] = &[
        (0.0, 15.0, "red"),
        (15.0, 45.0, "orange"),
        (45.0, 70.0, "yellow"),
        (70.0, 160.0, "green"),
        (160.0, 195.0, "turquoise"),
        (195.0, 255.0, "blue"),
        (255.0, 290.0, "purple"),
        (290.0, 340.0, "pink"),
        (340.0, 360.0, "red"),
    ];
    let &(lo, hi, name) = BANDS.iter().find(|(lo, hi, _)| (*lo..*hi).contains(&hue))?;
    let near_edge = (hue - lo < 6.0 && lo > 0.0) || (hi - hue < 6.0 && hi < 360.0);
    if near_edge {
        return None;
    }
    if name == "orange" && max < 0.55 {
        return Some("brown");
    }
    Some(name)
}

/// One clause: an imperative ("turn left at the sofa") can follow "once you"; a statement ("you will see …")
/// cannot. `lead` is a subordinate form ("after entering the kitchen") that may open the next clause.
#[derive(Debug, Clone)]
struct Clause {
    text: String,
    imperative: bool,
    lead: Option<String>,
    /// A remark that makes a sentence of its own.
    alone: bool,
    /// Which clauses go first when an instruction is cut to length: 0 never (start, goal), 4 first (remarks).
    rank: u8,
}

fn imperative(text: &str) -> bool {
    const NOT: &[&str] = &[
        "you ",
        "there ",
        "your ",
        "the ",
        "this ",
        "do not",
        "at ",
        "when ",
        "once ",
        "upon ",
        "by ",
        "in ",
        "a ",
        "an ",
        "after ",
        "on ",
        "as ",
        "inside",
        "having",
        "some ",
        "keep an eye",
        "look out",
    ];
    !NOT.iter().any(|p| text.starts_with(p))
}

impl Clause {
    fn new(text: String) -> Self {
        Self { imperative: imperative(&text), text, lead: None, alone: false, rank: 4 }
    }
}

/// What an instruction may name, and how wordy it is.
#[derive(Debug)]
pub(crate) struct Realiser<'r> {
    pub rng: &'r mut ChaCha8Rng,
    pub rooms: bool,
    pub things: bool,
    /// Probability of each optional detail (distances, adjectives, landmarks, remarks), drawn per instruction.
    pub detail: f64,
    /// Whether optional events may be left out (mixed instructions skip some, as people do).
    pub skim: bool,
    /// Object mentions still owed to reach two (the objects-only style must name two), and those said so far.
    pub owed: usize,
    pub said: usize,
    /// Metres walked since the last clause.
    pub pending: f64,
}

impl Realiser<'_> {
    fn chance(&mut self, p: f64) -> bool {
        self.rng.random_bool(p.clamp(0.0, 1.0))
    }

    fn pick(&mut self, table: &[&'static str]) -> &'static str {
        pick(self.rng, table)
    }

    fn mv(&mut self) -> String {
        let m = self.pick(lx::MOVE);
        if self.chance(0.12 * self.detail) { format!("{m} {}", self.pick(lx::ADVERBS)) } else { m.to_owned() }
    }

    fn room_word(&mut self, r: &RoomRef) -> &'static str {
        let words: Vec<&'static str> = room_words(r.kind)
            .iter()
            .copied()
            .filter(|w| (*w != lx::MASTER_BEDROOM || r.master) && (*w != lx::POWDER_ROOM || r.powder))
            .collect();
        // The generator's own name half the time, so the canonical words stay the commonest.
        if self.chance(0.5) { r.kind.name() } else { pick(self.rng, &words) }
    }

    /// "the small bathroom", "the long hallway", "the bathroom next to the bedroom".
    pub(crate) fn room_phrase(&mut self, r: &RoomRef) -> String {
        let word = self.room_word(r);
        let adjective = if word == lx::MASTER_BEDROOM || !self.chance(self.detail * 0.45) {
            None
        } else if r.long && (r.kind == RoomType::Hallway || self.chance(0.5)) {
            Some(self.pick(lx::LONG))
        } else if r.empty && self.chance(0.5) {
            Some(self.pick(lx::EMPTY))
        } else if r.windowless && self.chance(0.25) {
            Some(self.pick(lx::WINDOWLESS))
        } else {
            match r.size {
                Size::Small => Some(self.pick(lx::SMALL)),
                Size::Large => Some(self.pick(lx::LARGE)),
                Size::Typical => None,
            }
        };
        let base = match adjective {
            Some(a) => format!("the {a} {word}"),
            None => format!("the {word}"),
        };
        match &r.neighbour {
            Some(n) if self.chance(self.detail * 0.2) => {
                let other = format!("the {}", self.room_word(n));
                fill(self.pick(lx::ROOM_NEXT_TO), &[("r", &base), ("r2", &other)])
            }
            _ => base,
        }
    }

    fn object_word(&mut self, o: &ObjRef) -> &'static str {
        let words = object_words(&o.name);
        let first = words.first().copied().unwrap_or("");
        if self.chance(0.5) { first } else { pick(self.rng, words) }
    }

    /// "the sofa", "the green couch"; with `definite` false "a sofa", "an oven", "some clothes".
    fn object(&mut self, o: &ObjRef, definite: bool) -> String {
        let word = self.object_word(o);
        let colour = if self.chance(self.detail * 0.15) { colour_word(o.category) } else { None };
        let size = match (o.tall, o.wide) {
            _ if colour.is_some() || !self.chance(self.detail * 0.3) => None,
            (Some(true), _) => Some(self.pick(lx::OBJ_TALL)),
            (Some(false), _) if o.wide.is_none() || self.chance(0.5) => Some(self.pick(lx::OBJ_LOW)),
            (_, Some(true)) => Some(self.pick(lx::OBJ_WIDE)),
            (_, Some(false)) => Some(self.pick(lx::OBJ_NARROW)),
            _ => None,
        };
        let phrase = match colour.or(size) {
            Some(c) => format!("{c} {word}"),
            None => word.to_owned(),
        };
        let placement = match object_kind(&o.name).map(|k| k.placement) {
            _ if !definite || !self.chance(self.detail * 0.12) => None,
            Some(Placement::AgainstWall) => Some(self.pick(lx::AGAINST_WALL)),
            Some(Placement::OnWall) => Some(self.pick(lx::ON_WALL)),
            Some(Placement::Free) => Some(self.pick(lx::FREE_STANDING)),
            None => None,
        };
        if let Some(p) = placement {
            format!("the {phrase} {p}")
        } else if definite {
            format!("the {phrase}")
        } else if o.name == "clothes" && colour.or(size).is_none() {
            format!("some {phrase}")
        } else if phrase.starts_with(['a', 'e', 'i', 'o', 'u']) {
            format!("an {phrase}")
        } else {
            format!("a {phrase}")
        }
    }

    /// Whether to leave out an optional door or landmark (mixed style, or objects style once two are sure).
    fn may_skip(&mut self, p: f64) -> bool {
        let can = self.skim || (self.owed == 0 && !self.rooms);
        let skip = can && self.chance(if self.skim { p } else { p * 0.7 });
        if !skip {
            self.said += 1;
        }
        skip
    }

    fn pronoun(o: &ObjRef) -> &'static str {
        if o.name == "clothes" { "them" } else { "it" }
    }

    fn turn(&mut self, turn: Turn, angle: f64) -> String {
        // Now and then in degrees, when the angle is within 8° of a round one.
        if turn != Turn::Straight && self.chance(0.12 * self.detail) {
            let side = if angle > 0.0 { "right" } else { "left" };
            if let Some((_, words)) = lx::DEGREES.iter().find(|(d, _)| (d - angle.abs()).abs() < 8.0) {
                return fill(self.pick(lx::TURN_DEGREES), &[("n", words), ("s", side)]);
            }
        }
        match turn {
            Turn::Straight => self.pick(lx::FORWARD).to_owned(),
            Turn::Slight(s) => fill(self.pick(lx::SLIGHT), &[("s", s.word())]),
            Turn::Sharp(s) => fill(self.pick(lx::TURN), &[("s", s.word())]),
            Turn::Around => self.pick(lx::AROUND).to_owned(),
        }
    }

    fn distance(&mut self, metres: f64) -> String {
        if metres < 2.0 {
            return self.pick(lx::FEW_STEPS).to_owned();
        }
        if self.chance(0.25) && metres <= 20.0 {
            let template = self.pick(lx::METRES_DIGITS);
            let n = if template.ends_with("feet") {
                metres * 3.28
            } else if template.ends_with("steps") {
                metres / 0.75
            } else {
                metres
            };
            if let Some(d) = lx::DIGITS.get(n.round() as usize) {
                return fill(template, &[("n", d)]);
            }
        }
        let number = |n: f64| lx::NUMBERS.get(n.round() as usize).copied();
        let feet = number(metres * 3.28).filter(|_| self.chance(0.2));
        let steps = number(metres / 0.75).filter(|_| self.chance(0.25));
        match (feet, steps) {
            (Some(n), _) => fill(self.pick(lx::FEET), &[("n", n)]),
            (None, Some(n)) => fill(self.pick(lx::STEPS), &[("n", n)]),
            _ => match number(metres) {
                Some(n) => fill(self.pick(lx::METRES), &[("n", n)]),
                None => self.pick(lx::FEW_STEPS).to_owned(),
            },
        }
    }

    fn ordinal(&mut self, n: usize, of: usize) -> Option<&'static str> {
        if n == of && n > 1 && self.chance(0.5) {
            return Some(self.pick(lx::LAST));
        }
        lx::ORDINALS.get(n.wrapping_sub(1)).copied()
    }

    fn door(&mut self, place: DoorPlace) -> String {
        match place {
            DoorPlace::Side { side, of: 1, .. } => fill(self.pick(lx::DOOR_SIDE), &[("s", side.word())]),
            DoorPlace::Side { side, n, of } => match self.ordinal(n, of) {
                Some(ord) => fill(self.pick(lx::DOOR_ORDINAL), &[("n", ord), ("s", side.word())]),
                None => self.pick(lx::DOOR_PLAIN).to_owned(),
            },
            DoorPlace::Ahead => self.pick(lx::DOOR_AHEAD).to_owned(),
            DoorPlace::Unknown => self.pick(lx::DOOR_PLAIN).to_owned(),
        }
    }

    fn enter(&mut self, r: &RoomRef) -> Clause {
        let room = self.room_phrase(r);
        let m = self.mv();
        let text = match self.rng.random_range(0..10) {
            0 | 1 => fill(self.pick(lx::ENTER_STATE), &[("r", &room)]),
            2 => {
                let f = self.pick(lx::FORWARD);
                fill(self.pick(lx::UNTIL_ROOM), &[("f", f), ("r", &room)])
            }
            _ => fill(self.pick(lx::ENTER), &[("m", &m), ("r", &room)]),
        };
        let lead = fill(self.pick(lx::ENTER_LEAD), &[("r", &room)]);
        Clause { lead: Some(lead), ..Clause::new(text) }
    }

    /// The clause of one event, or `None` when the style does not say it.
    fn clause(&mut self, event: &Event) -> Option<Clause> {
        let m = self.mv();
        let clause = match event {
            Event::Start { turn, angle, room, leaves } => {
                let t = self.turn(*turn, *angle);
                let rest = match room {
                    Some(r) if self.rooms => {
                        let room = self.room_phrase(r);
                        let table = if *leaves { lx::EXIT } else { lx::ACROSS };
                        Some(fill(self.pick(table), &[("m", &m), ("r", &room)]))
                    }
                    Some(_) if self.chance(0.4) => {
                        let table = if *leaves { lx::EXIT_GENERIC } else { lx::ACROSS_GENERIC };
                        Some(fill(self.pick(table), &[("m", &m)]))
                    }
                    _ => None,
                };
                match rest {
                    Some(rest) if *turn == Turn::Straight && self.chance(0.5) => rest,
                    Some(rest) => format!("{t} and {rest}"),
                    None => t,
                }
            }
            Event::Walk { .. } => return None,
            Event::Turn { turn, angle, at } => {
                // People skip most slight bends and some turns; R2R instructions name two or three turns.
                let keep = match turn {
                    Turn::Slight(_) => 0.15 + 0.2 * self.detail,
                    Turn::Around => 1.0,
                    _ => 0.55 + 0.35 * self.detail - if self.skim { 0.2 } else { 0.0 },
                };
                if !self.chance(keep) {
                    return None;
                }
                let t = self.turn(*turn, *angle);
                match at {
                    Some(o) if self.things && self.chance(0.2 + 0.4 * self.detail) => {
                        let o = self.object(o, true);
                        let table = if self.chance(0.3) { lx::TURN_AT_FRONT } else { lx::TURN_AT };
                        fill(self.pick(table), &[("t", &t), ("o", &o)])
                    }
                    _ => t,
                }
            }
            Event::Door { place, into } => {
                if self.things {
                    if self.may_skip(0.6) {
                        return into.as_ref().filter(|_| self.rooms).map(|r| self.enter(r));
                    }
                    let x = self.door(*place);
                    match into {
                        Some(r) if self.rooms => {
                            let room = self.room_phrase(r);
                            fill(self.pick(lx::THROUGH_DOOR_INTO), &[("m", &m), ("x", &x), ("r", &room)])
                        }
                        _ => fill(self.pick(lx::THROUGH_DOOR), &[("m", &m), ("x", &x)]),
                    }
                } else {
                    let r = into.as_ref()?;
                    match *place {
                        DoorPlace::Side { side, n, of } if of > 1 && self.chance(0.6) => {
                            let ord = self.ordinal(n, of)?;
                            let room = self.room_phrase(r);
                            let table = lx::OPENING_INTO;
                            fill(self.pick(table), &[("m", &m), ("n", ord), ("s", side.word()), ("r", &room)])
                        }
                        DoorPlace::Side { side, .. } if self.chance(0.5) => {
                            let room = self.room_phrase(r);
                            fill(self.pick(lx::OPENING_SIDE_INTO), &[("s", side.word()), ("r", &room)])
                        }
                        DoorPlace::Ahead if self.chance(0.4) => {
                            let room = self.room_phrase(r);
                            fill(self.pick(lx::OPENING_AHEAD_INTO), &[("m", &m), ("r", &room)])
                        }
                        _ => return Some(self.enter(r)),
                    }
                }
            }
            Event::Enter(r) if self.rooms => return Some(self.enter(r)),
            Event::Enter(_) if self.chance(0.4) => fill(self.pick(lx::ENTER_GENERIC), &[("m", &m)]),
            Event::PassRoom { room, side } if self.rooms => {
                if !self.chance(0.15 + 0.35 * self.detail) {
                    return None;
                }
                let r = self.room_phrase(room);
                let table = if self.things && self.chance(0.3) { lx::PASS_ROOM_DOOR } else { lx::PASS_ROOM };
                fill(self.pick(table), &[("m", &m), ("r", &r), ("s", side.word())])
            }
            Event::Pass { object, side } if self.things => {
                if self.may_skip(0.65) {
                    return None;
                }
                let it = Self::pronoun(object);
                match self.rng.random_range(0..3) {
                    0 => {
                        let o = self.object(object, true);
                        fill(self.pick(lx::PASS), &[("m", &m), ("o", &o)])
                    }
                    1 => {
                        let o = self.object(object, true);
                        fill(self.pick(lx::PASS_SIDE), &[("m", &m), ("o", &o), ("s", side.word()), ("it", it)])
                    }
                    _ => {
                        let a = self.object(object, false);
                        fill(self.pick(lx::PASS_SEE), &[("a", &a), ("s", side.word())])
                    }
                }
            }
            Event::Goal { room, object, between } => {
                let st = self.pick(lx::STOP);
                let p = self.pick(lx::NEAR);
                let room = room.as_ref().filter(|_| self.rooms);
                let object = object.as_ref().filter(|_| self.things);
                match (room, object) {
                    (Some(r), Some(o)) => {
                        let (r, it) = (self.room_phrase(r), Self::pronoun(o));
                        let (the, a) = (self.object(o, true), self.object(o, false));
                        let slots = [("st", st), ("p", p), ("o", &the), ("a", &a), ("r", &r), ("it", it)];
                        fill(self.pick(lx::GOAL_ROOM_OBJECT), &slots)
                    }
                    (Some(r), None) => {
                        let r = self.room_phrase(r);
                        fill(self.pick(lx::GOAL_ROOM), &[("st", st), ("r", &r)])
                    }
                    (None, Some(o)) => match between {
                        Some(o2) if self.chance(0.35) => {
                            let (o, o2) = (self.object(o, true), self.object(o2, true));
                            fill(self.pick(lx::GOAL_BETWEEN), &[("st", st), ("o", &o), ("o2", &o2)])
                        }
                        _ => {
                            let (the, a, it) = (self.object(o, true), self.object(o, false), Self::pronoun(o));
                            let slots = [("st", st), ("p", p), ("o", &the), ("a", &a), ("it", it)];
                            fill(self.pick(lx::GOAL_OBJECT), &slots)
                        }
                    },
                    (None, None) => self.pick(lx::GOAL_PLAIN).to_owned(),
                }
            }
            _ => return None,
        };
        Some(Clause::new(clause))
    }

    /// The one-sentence brief instruction, or `None` without a goal room and object.
    pub(crate) fn brief(&mut self, events: &[Event]) -> Option<String> {
        let Some(Event::Goal { room: Some(r), object: Some(o), .. }) = events.last() else { return None };
        let (st, p, it) = (self.pick(lx::STOP), self.pick(lx::NEAR), Self::pronoun(o));
        let (r, o) = (self.room_phrase(r), self.object(o, true));
        let text = fill(self.pick(lx::BRIEF), &[("st", st), ("p", p), ("r", &r), ("o", &o), ("it", it)]);
        Some(capitalise(&text) + ".")
    }

    /// A remark on the whole path (its length, rooms or turns), said before the first clause; only true ones.
    fn summary(&mut self, events: &[Event]) -> Option<Clause> {
        let metres: f64 = events.iter().map(|e| if let Event::Walk { metres } = e { *metres } else { 0.0 }).sum();
        let mut rooms: Vec<u32> = events
            .iter()
            .filter_map(|e| match e {
                Event::Start { room: Some(r), .. } | Event::Enter(r) | Event::Door { into: Some(r), .. } => Some(r.id),
                _ => None,
            })
            .collect();
        rooms.sort_unstable();
        rooms.dedup();
        let turns = events.iter().filter(|e| matches!(e, Event::Turn { .. })).count();
        let number = |n: usize| lx::NUMBERS.get(n).copied();
        let text = match self.rng.random_range(0..5) {
            4 => fill(self.pick(lx::SUMMARY_TIME), &[("n", number(metres.round() as usize)?)]),
            0 if metres < 7.0 => self.pick(lx::SUMMARY_SHORT).to_owned(),
            0 if metres > 11.0 => self.pick(lx::SUMMARY_LONG).to_owned(),
            1 if self.rooms && rooms.len() >= 2 => fill(self.pick(lx::SUMMARY_ROOMS), &[("n", number(rooms.len())?)]),
            2 if turns >= 2 => fill(self.pick(lx::SUMMARY_TURNS), &[("n", number(turns)?)]),
            3 if self.rooms => {
                let Some(Event::Start { room: Some(r), .. }) = events.first() else { return None };
                let r = self.room_phrase(r);
                fill(self.pick(lx::START_IN), &[("r", &r)])
            }
            _ => return None,
        };
        Some(Clause::new(text))
    }

    /// A check that the goal is reached, by its object or room.
    fn confirm(&mut self, goal: &Event) -> Option<Clause> {
        let Event::Goal { room, object, .. } = goal else { return None };
        let text = match (room.as_ref().filter(|_| self.rooms), object.as_ref().filter(|_| self.things)) {
            (_, Some(o)) if !self.rooms || self.chance(0.5) => {
                let a = self.object(o, false);
                fill(self.pick(lx::CONFIRM_OBJECT), &[("a", &a)])
            }
            (Some(r), _) => {
                let r = self.room_phrase(r);
                fill(self.pick(lx::CONFIRM_ROOM), &[("r", &r)])
            }
            _ => return None,
        };
        Some(Clause { imperative: false, ..Clause::new(text) })
    }

    /// The instruction of `events`.
    pub(crate) fn instruction(&mut self, events: &[Event]) -> String {
        let mut clauses: Vec<Clause> = Vec::new();
        if self.chance(0.35 * self.detail)
            && let Some(c) = self.summary(events)
        {
            clauses.push(c);
        }
        for (i, e) in events.iter().enumerate() {
            if i + 1 == events.len() && self.chance(0.2 * self.detail) {
                clauses.push(Clause::new(self.pick(lx::HINTS).to_owned()));
            }
            // The objects-only style must keep enough doors and landmarks that two objects are named.
            if !self.rooms {
                let later = events[i + 1..]
                    .iter()
                    .filter(|e| {
                        matches!(e, Event::Door { .. } | Event::Pass { .. } | Event::Goal { object: Some(_), .. })
                    })
                    .count();
                self.owed = 2usize.saturating_sub(later + self.said);
            }
            // Distances add up over unsaid turns; one is said only for a stretch nothing else described.
            if let Event::Walk { metres } = e {
                self.pending += metres;
                continue;
            }
            if matches!(e, Event::Turn { .. } | Event::Goal { .. })
                && self.pending >= 1.5
                && self.chance(self.detail * 0.3)
            {
                let (m, d) = (self.mv(), self.distance(self.pending));
                let text = fill(self.pick(lx::FORWARD_DISTANCE), &[("m", &m), ("d", &d)]);
                clauses.push(Clause { rank: 3, ..Clause::new(text) });
            }
            if let Some(mut c) = self.clause(e) {
                c.rank = match e {
                    Event::Start { .. } | Event::Goal { .. } => 0,
                    Event::Turn { turn: Turn::Slight(_), .. } => 3,
                    Event::Door { .. } | Event::Enter(_) | Event::Turn { .. } => 1,
                    Event::Pass { .. } => 2,
                    _ => 3,
                };
                clauses.push(c);
                self.pending = 0.0;
            }
            if i + 1 == events.len()
                && self.chance(0.15 * self.detail)
                && let Some(c) = self.confirm(e)
            {
                clauses.push(c);
            }
            if i > 0 && i + 2 < events.len() && self.chance(0.03 * self.detail) {
                let table = if self.chance(0.5) { lx::ENCOURAGE } else { lx::CAUTION };
                clauses.push(Clause { imperative: false, alone: true, ..Clause::new(self.pick(table).to_owned()) });
            }
        }
        self.trim(&mut clauses);
        self.join(clauses)
    }

    /// Cut an instruction towards a length drawn like R2R's (log-normal, median 24 words, p90 about 40): drop
    /// remarks first, then slight turns and distances, landmarks, and at last doors, rooms and turns, never the start
    /// or the goal, nor an object the objects-only style needs for its two.
    fn trim(&mut self, clauses: &mut Vec<Clause>) {
        let z = {
            // Box-Muller from two uniforms.
            let (u, v): (f64, f64) = (self.rng.random_range(1e-9..1.0), self.rng.random_range(0.0..1.0));
            (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
        };
        let target = TARGET_MEDIAN * (TARGET_SIGMA * z).exp();
        let words = |cs: &[Clause]| cs.iter().map(|c| c.text.split_whitespace().count() as f64 + 0.6).sum::<f64>();
        let objects = |cs: &[Clause]| cs.iter().map(|c| count_terms(&c.text).objects).sum::<usize>();
        for rank in (1..=4).rev() {
            while words(clauses) > target {
                let candidates: Vec<usize> = (0..clauses.len())
                    .filter(|&i| clauses[i].rank == rank)
                    .filter(|&i| self.rooms || objects(clauses) - count_terms(&clauses[i].text).objects >= 2)
                    .collect();
                let Some(&i) = candidates.choose(self.rng) else { break };
                clauses.remove(i);
            }
        }
    }

    fn pair(&mut self, a: &Clause, b: &Clause) -> String {
        match self.rng.random_range(0..10) {
            0 | 1 if a.lead.is_some() && b.imperative => format!("{}, {}", a.lead.as_deref().unwrap_or(""), b.text),
            2 | 3 if a.imperative && b.imperative => format!("{} {}, {}", self.pick(lx::ONCE), a.text, b.text),
            4 if b.imperative => format!("{} before you {}", a.text, b.text),
            _ => {
                let and = self.pick(&lx::AND[..6]);
                format!("{} {and} {}", a.text, b.text)
            }
        }
    }

    fn join(&mut self, clauses: Vec<Clause>) -> String {
        let mut sentences: Vec<String> = Vec::new();
        let mut i = 0;
        while i < clauses.len() {
            // Terse instructions pack clauses into few long sentences or keep them short; both occur in R2R.
            let size = match self.rng.random_range(0..10) {
                0..=2 => 1,
                3..=7 => 2,
                _ => 3,
            }
            .min(clauses.len() - i);
            // A remark stands alone, and ends the group before it.
            let size = match clauses[i..i + size].iter().position(|c| c.alone) {
                Some(0) => 1,
                Some(k) => k,
                None => size,
            };
            let group = &clauses[i..i + size];
            let text = match group {
                [a] => a.text.clone(),
                [a, b] => self.pair(a, b),
                _ => {
                    let head: Vec<&str> = group[..group.len() - 1].iter().map(|c| c.text.as_str()).collect();
                    let and = if self.chance(0.5) { "and" } else { "and then" };
                    format!("{} {and} {}", head.join(", "), group[group.len() - 1].text)
                }
            };
            let last = i + size == clauses.len();
            let text = if !sentences.is_empty() && last && self.chance(0.35) {
                format!("{} {text}", self.pick(lx::FINALLY))
            } else if !sentences.is_empty() && self.chance(0.3) {
                format!("{} {text}", self.pick(lx::NEXT))
            } else {
                text
            };
            sentences.push(text);
            i += size;
        }
        if let Some(first) = sentences.first_mut() {
            if self.chance(0.12) && imperative(first) {
                *first = format!("{} {first}", self.pick(lx::POLITE));
            }
            if self.chance(0.12 * self.detail) {
                *first = format!("{} {first}", self.pick(lx::OPENERS));
            }
        }
        let mut out: Vec<String> = sentences.iter().map(|s| capitalise(&s.replace(" , ", ", ")) + ".").collect();
        if self.chance(0.25 * self.detail) {
            out.push(capitalise(self.pick(lx::CLOSERS)));
        }
        out.join(" ")
    }
}

/// Median of the drawn instruction lengths, words (R2R train: 24; a little above, as short paths cannot reach it).
const TARGET_MEDIAN: f64 = 30.0;
/// Log-normal spread of the drawn lengths (R2R train: p90/p50 = 40/24).
const TARGET_SIGMA: f64 = 0.42;

/// Draw how wordy one instruction is.
pub(crate) fn draw_detail(rng: &mut impl Rng) -> f64 {
    // Most instructions are plain, a few elaborate (R2R's lengths are skewed to the right).
    0.1 + 0.9 * rng.random_range(0.0f64..1.0).powf(1.5)
}
