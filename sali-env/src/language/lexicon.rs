//! The phrase tables: names and synonyms of rooms and objects, and the templates of every clause.
//!
//! Templates hold slots in braces, filled by the realiser: `{r}` a room phrase, `{o}` an object phrase with "the",
//! `{a}` one with "a"/"an", `{s}` a side (left, right), `{d}` a distance, `{m}` a movement verb, `{x}` a door phrase,
//! `{p}` a "next to" preposition, `{t}` a turn clause, `{n}` an ordinal. Everything else in a table is emitted as is,
//! so [`super::vocabulary`] reads the grammar's words from these tables alone. Filler text must contain no room or
//! object term of `sali_eval::subsets` (no "hall", "entrance", "door", "light", "bar", ...): the styles rely on it.

use crate::priors::RoomType;

/// Words for each room type; the first is the generator's name ([`RoomType::name`]). Each is exactly one room term
/// and no object term of `sali_eval::subsets`. "master bedroom" is said only of a house's largest bedroom, "powder
/// room" only of a bathroom with neither bathtub nor shower.
pub(crate) const ROOM_WORDS: &[(RoomType, &[&str])] = &[
    (RoomType::Kitchen, &["kitchen"]),
    (RoomType::Bathroom, &["bathroom", "restroom", "washroom", "powder room"]),
    (RoomType::Bedroom, &["bedroom", "guest room", "master bedroom"]),
    (RoomType::LivingRoom, &["living room", "lounge", "sitting room", "living area"]),
    (RoomType::DiningRoom, &["dining room", "dining area"]),
    (RoomType::Hallway, &["hallway", "hall", "corridor"]),
    (RoomType::LaundryRoom, &["laundry room", "laundry", "utility room"]),
    (RoomType::Office, &["office", "study", "home office"]),
    (RoomType::Closet, &["closet", "storage closet"]),
    (RoomType::Entryway, &["entryway", "foyer", "entrance", "entry"]),
    (RoomType::FamilyRoom, &["family room", "den"]),
];

/// Room words said only when a fact about the room holds (see [`ROOM_WORDS`]).
pub(crate) const MASTER_BEDROOM: &str = "master bedroom";
/// See [`MASTER_BEDROOM`].
pub(crate) const POWDER_ROOM: &str = "powder room";

/// Words for each object name of the catalogue (and doors); the first is the catalogue's name. Each is exactly one
/// object term and no room term of `sali_eval::subsets`.
pub(crate) const OBJECT_WORDS: &[(&str, &[&str])] = &[
    ("refrigerator", &["refrigerator", "fridge"]),
    ("oven", &["oven", "stove"]),
    ("counter", &["counter", "countertop"]),
    ("sink", &["sink"]),
    ("dishwasher", &["dishwasher"]),
    ("stool", &["stool", "bar stool"]),
    ("toilet", &["toilet"]),
    ("bathtub", &["bathtub", "tub"]),
    ("shower", &["shower", "shower stall"]),
    ("towel", &["towel"]),
    ("mirror", &["mirror"]),
    ("bed", &["bed"]),
    ("nightstand", &["nightstand", "night stand", "bedside table"]),
    ("wardrobe", &["wardrobe"]),
    ("dresser", &["dresser"]),
    ("sofa", &["sofa", "couch"]),
    ("armchair", &["armchair", "easy chair"]),
    ("tv", &["tv", "television"]),
    ("coffee table", &["coffee table"]),
    ("plant", &["plant", "potted plant", "house plant"]),
    ("picture", &["picture", "painting", "artwork", "framed picture"]),
    ("lamp", &["lamp", "floor lamp", "standing lamp"]),
    ("fireplace", &["fireplace"]),
    ("bookshelf", &["bookshelf", "bookcase"]),
    ("dining table", &["dining table", "dinner table"]),
    ("chair", &["chair"]),
    ("cabinet", &["cabinet", "cupboard"]),
    ("washing machine", &["washing machine", "washer"]),
    ("dryer", &["dryer", "tumble dryer"]),
    ("hamper", &["hamper", "basket"]),
    ("shelf", &["shelf", "shelving unit", "set of shelves"]),
    ("desk", &["desk", "writing desk"]),
    ("clothes", &["clothes", "hanging clothes"]),
    ("bench", &["bench"]),
    ("vase", &["vase", "urn"]),
    ("door", &["door", "doorway", "open door", "open doorway"]),
    ("window", &["window"]),
];

/// Colour names the realiser may read off the renderer's albedo (see `realise::colour_word`).
pub(crate) const COLOURS: &[&str] =
    &["red", "orange", "yellow", "green", "turquoise", "blue", "purple", "pink", "brown", "grey", "white"];

/// Adjectives of a room smaller than most of its type.
pub(crate) const SMALL: &[&str] = &[
    "small",
    "little",
    "tiny",
    "compact",
    "modest",
    "cosy",
    "snug",
    "cramped",
    "petite",
    "poky",
    "pokey",
    "minute",
    "diminutive",
    "miniature",
    "pint-sized",
];
/// Adjectives of a room larger than most of its type.
pub(crate) const LARGE: &[&str] = &[
    "large",
    "big",
    "spacious",
    "roomy",
    "huge",
    "generous",
    "sizeable",
    "grand",
    "vast",
    "ample",
    "massive",
    "enormous",
    "expansive",
    "airy",
    "capacious",
    "oversized",
    "wide open",
];
/// Adjectives of an elongated room.
pub(crate) const LONG: &[&str] = &[
    "long",
    "narrow",
    "elongated",
    "lengthy",
    "skinny",
    "slim",
    "extended",
    "stretched",
    "lengthened",
    "long thin",
    "tunnel-like",
];

/// Ordinals of doors and rooms counted along the walk.
pub(crate) const ORDINALS: &[&str] = &["first", "second", "third", "fourth"];
/// The last of a side.
pub(crate) const LAST: &[&str] = &["last", "final", "farthest"];
/// Number words for distances.
pub(crate) const NUMBERS: &[&str] = &[
    "zero",
    "one",
    "two",
    "three",
    "four",
    "five",
    "six",
    "seven",
    "eight",
    "nine",
    "ten",
    "eleven",
    "twelve",
    "thirteen",
    "fourteen",
    "fifteen",
    "sixteen",
    "seventeen",
    "eighteen",
    "nineteen",
    "twenty",
];
/// Sides.
pub(crate) const SIDES: &[&str] = &["left", "right"];

/// Distances shorter than two metres.
pub(crate) const FEW_STEPS: &[&str] = &[
    "a few steps",
    "a couple of steps",
    "a short distance",
    "a little way",
    "a step or two",
    "a few paces",
    "just a bit",
    "a tiny bit",
    "barely a metre",
    "a tad",
    "one or two steps",
    "a pace or two",
    "very little",
];
/// Distance templates with a number: `{n}` is a number word.
pub(crate) const METRES: &[&str] = &[
    "about {n} metres",
    "roughly {n} meters",
    "around {n} metres",
    "approximately {n} meters",
    "some {n} metres",
    "{n} or so metres",
    "nearly {n} meters",
];
/// Distance templates in feet (`{n}` feet).
pub(crate) const FEET: &[&str] = &["about {n} feet", "roughly {n} feet", "around {n} feet"];
/// Distance templates in steps (`{n}` steps).
pub(crate) const STEPS: &[&str] = &["about {n} steps", "roughly {n} paces", "{n} steps or so"];

/// Movement verbs (imperative), used before a preposition.
pub(crate) const MOVE: &[&str] = &[
    "walk",
    "go",
    "head",
    "proceed",
    "continue",
    "move",
    "step",
    "make your way",
    "travel",
    "carry on",
    "keep walking",
    "keep going",
    "stroll",
    "wander",
    "advance",
    "hurry",
    "amble",
    "stride",
    "cut",
    "saunter",
    "march",
    "tread",
    "trek",
    "roam",
    "venture",
    "progress",
    "push on",
    "forge ahead",
    "press ahead",
    "pass",
    "meander",
    "jog",
    "trot",
    "tiptoe",
    "scoot",
    "ramble",
    "glide",
    "weave",
    "work your way",
    "wind your way",
    "thread your way",
    "find your way",
    "edge your way",
    "inch",
    "shuffle",
    "plod",
    "lope",
    "pad",
    "breeze",
    "zip",
    "nip",
    "dart",
    "hop",
    "cross over",
    "cruise",
];
/// Movement without a goal.
pub(crate) const FORWARD: &[&str] = &[
    "walk forward",
    "go straight ahead",
    "head forward",
    "move ahead",
    "continue straight",
    "keep going straight",
    "proceed forward",
    "walk straight ahead",
    "go forward",
    "carry on straight",
    "step forward",
    "keep walking forward",
    "continue ahead",
    "press on",
    "go on ahead",
    "move forward",
    "walk ahead",
    "advance",
    "head straight on",
    "keep moving",
    "walk on",
    "keep heading the same way",
    "maintain that direction",
    "stay on course",
    "hold your course",
    "stay straight",
    "keep straight on",
    "go onward",
    "continue onward",
    "walk onward",
    "proceed straight",
    "follow the path ahead",
    "keep walking straight",
    "go on straight",
    "proceed onward",
    "keep to your course",
    "head onwards",
    "march on",
    "push forward",
    "continue forwards",
    "walk forwards",
    "go ahead",
    "move onward",
    "keep advancing",
    "progress forward",
    "travel forward",
    "keep on going",
    "continue moving",
    "stay the course",
];
/// Movement with a distance `{d}`.
pub(crate) const FORWARD_DISTANCE: &[&str] = &[
    "{m} forward {d}",
    "{m} straight ahead for {d}",
    "{m} ahead {d}",
    "go {d} forward",
    "take {d} forward",
    "{m} straight for {d}",
    "{m} on for {d}",
];
/// Turns to a side `{s}` (sharp turns).
pub(crate) const TURN: &[&str] = &[
    "turn {s}",
    "turn to your {s}",
    "make a {s}",
    "take a {s}",
    "hang a {s}",
    "go {s}",
    "swing {s}",
    "turn to the {s}",
    "make a {s} turn",
    "head {s}",
    "pivot {s}",
    "take a {s} turn",
    "rotate {s}",
    "hook {s}",
    "spin {s}",
    "turn {s} immediately",
    "turn sharply {s}",
    "make a sharp {s}",
    "take a sharp {s}",
    "do a {s} turn",
    "turn hard {s}",
    "make a quick {s}",
    "take a quick {s}",
    "cut {s}",
    "swerve {s}",
    "wheel {s}",
    "steer {s}",
    "twist {s}",
    "spin to the {s}",
    "angle hard {s}",
    "turn off to the {s}",
    "peel off {s}",
    "break {s}",
    "cut across to the {s}",
];
/// Slight turns to a side `{s}`.
pub(crate) const SLIGHT: &[&str] = &[
    "veer {s}",
    "bear {s}",
    "veer slightly {s}",
    "bear slightly {s}",
    "curve {s}",
    "turn slightly {s}",
    "make a slight {s}",
    "keep to the {s}",
    "angle {s}",
    "drift {s}",
    "turn a bit to the {s}",
    "edge {s}",
    "bend {s}",
    "lean {s}",
    "go slightly {s}",
    "turn gently {s}",
    "follow the curve {s}",
    "shift {s}",
    "tilt {s}",
    "nudge {s}",
    "sidle {s}",
    "move over to the {s}",
    "stay {s}",
    "hug the {s}",
];
/// Turning around.
pub(crate) const AROUND: &[&str] = &[
    "turn around",
    "turn all the way around",
    "face the opposite direction",
    "turn back",
    "make a u-turn",
    "spin around",
    "double back",
    "turn round",
    "reverse direction",
    "about face",
    "turn yourself around",
    "do an about turn",
    "rotate all the way around",
    "swing around",
    "pivot around",
    "wheel around",
    "about-turn",
    "do a full turn",
    "face the other way",
    "turn to face behind you",
];
/// Turns at a landmark: `{t}` a turn clause, `{o}` the landmark.
pub(crate) const TURN_AT: &[&str] = &[
    "{t} at {o}",
    "{t} by {o}",
    "{t} when you reach {o}",
    "{t} once you get to {o}",
    "{t} as you come to {o}",
    "{t} just before {o}",
    "{t} beside {o}",
    "{t} as soon as you pass {o}",
    "{t} right after {o}",
    "{t} across from {o}",
];
/// Turns at a landmark, landmark first.
pub(crate) const TURN_AT_FRONT: &[&str] =
    &["at {o}, {t}", "when you reach {o}, {t}", "once you get to {o}, {t}", "by {o}, {t}", "upon reaching {o}, {t}"];

/// Leaving the start room `{r}`.
pub(crate) const EXIT: &[&str] = &[
    "{m} out of {r}",
    "exit {r}",
    "leave {r}",
    "get out of {r}",
    "step out of {r}",
    "head out of {r}",
    "come out of {r}",
    "depart {r}",
    "make your exit from {r}",
    "{m} away from {r}",
    "walk away from {r}",
    "leave {r} behind",
    "get yourself out of {r}",
    "exit out of {r}",
    "exit {r} entirely",
    "vacate {r}",
    "quit {r}",
    "withdraw from {r}",
    "clear out of {r}",
    "escape {r}",
    "abandon {r}",
    "emerge from {r}",
    "pull out of {r}",
    "back out of {r}",
];
/// Crossing the start room `{r}` without leaving it.
pub(crate) const ACROSS: &[&str] = &[
    "{m} across {r}",
    "{m} through {r}",
    "cross {r}",
    "traverse {r}",
    "{m} to the other side of {r}",
    "{m} along {r}",
    "{m} further into {r}",
    "{m} down {r}",
    "{m} up {r}",
    "follow {r}",
    "{m} the length of {r}",
    "{m} straight through {r}",
    "make your way across {r}",
    "{m} past the middle of {r}",
    "{m} the width of {r}",
    "{m} diagonally across {r}",
    "{m} over to the far side of {r}",
    "{m} deeper into {r}",
    "head across {r}",
    "wander through {r}",
];
/// Entering a room `{r}`.
pub(crate) const ENTER: &[&str] = &[
    "{m} into {r}",
    "enter {r}",
    "{m} inside {r}",
    "step into {r}",
    "come into {r}",
    "pass into {r}",
    "cross into {r}",
    "duck into {r}",
    "get into {r}",
    "go on into {r}",
    "{m} on into {r}",
    "{m} toward {r}",
    "{m} towards {r}",
    "venture into {r}",
    "wander into {r}",
    "head inside {r}",
    "make it into {r}",
    "move on into {r}",
    "walk right into {r}",
    "cross the threshold into {r}",
    "go in to {r}",
    "{m} in to {r}",
    "pop into {r}",
    "proceed into {r}",
    "emerge into {r}",
    "arrive in {r}",
    "slip inside {r}",
    "nip into {r}",
    "push on into {r}",
    "wander inside {r}",
    "walk straight into {r}",
    "move inside {r}",
    "head directly into {r}",
    "stride into {r}",
];
/// Entering a room `{r}`, said as what will happen (not an imperative).
pub(crate) const ENTER_STATE: &[&str] = &[
    "you will enter {r}",
    "you will find yourself in {r}",
    "you should now be in {r}",
    "you will come into {r}",
    "you are now in {r}",
    "this leads you into {r}",
    "you will end up in {r}",
    "you will arrive in {r}",
    "you will reach {r}",
    "this brings you into {r}",
    "this takes you to {r}",
    "that will bring you to {r}",
    "soon you will be in {r}",
    "you will emerge into {r}",
    "you will step into {r}",
    "you will be standing in {r}",
    "this opens into {r}",
    "you arrive in {r}",
];
/// Entering a room `{r}` as a subordinate lead ("after entering the kitchen, ...").
pub(crate) const ENTER_LEAD: &[&str] = &[
    "after entering {r}",
    "upon entering {r}",
    "on entering {r}",
    "once inside {r}",
    "once you are in {r}",
    "when you get into {r}",
    "as soon as you enter {r}",
    "having entered {r}",
    "inside {r}",
    "the moment you enter {r}",
    "once you have stepped into {r}",
    "upon arrival in {r}",
    "after walking into {r}",
    "on arriving in {r}",
];
/// Walking until a room `{r}`.
pub(crate) const UNTIL_ROOM: &[&str] = &[
    "{f} until you reach {r}",
    "{f} until you get to {r}",
    "{f} until you arrive in {r}",
    "{f} till you are in {r}",
    "{f} and you will reach {r}",
];
/// Going through a door phrase `{x}`.
pub(crate) const THROUGH_DOOR: &[&str] = &[
    "{m} through {x}",
    "pass through {x}",
    "exit through {x}",
    "step through {x}",
    "go out through {x}",
    "take {x}",
    "use {x}",
    "{m} out {x}",
    "slip through {x}",
    "cross the threshold of {x}",
    "walk out via {x}",
    "leave by {x}",
    "exit via {x}",
];
/// Going through a door phrase `{x}` into a room `{r}`.
pub(crate) const THROUGH_DOOR_INTO: &[&str] = &[
    "{m} through {x} into {r}",
    "take {x} into {r}",
    "go through {x} to {r}",
    "pass through {x} and into {r}",
    "use {x} to enter {r}",
    "enter {r} through {x}",
    "step through {x} into {r}",
    "cross through {x} into {r}",
    "go via {x} into {r}",
    "{m} through {x}, entering {r}",
];
/// Door phrases (with the object term "door"); `{n}` ordinal, `{s}` side.
pub(crate) const DOOR_ORDINAL: &[&str] = &[
    "the {n} door on the {s}",
    "the {n} door on your {s}",
    "the {n} doorway on the {s}",
    "the {n} doorway to your {s}",
    "the {n} door to the {s}",
    "the {n} open door on your {s}",
];
/// The only door on a side `{s}`.
pub(crate) const DOOR_SIDE: &[&str] = &["the door on the {s}", "the door on your {s}", "the doorway to your {s}"];
/// A door ahead.
pub(crate) const DOOR_AHEAD: &[&str] = &[
    "the door ahead",
    "the door in front of you",
    "the doorway straight ahead",
    "the open door ahead of you",
    "the doorway facing you",
];
/// A door without position.
pub(crate) const DOOR_PLAIN: &[&str] =
    &["the door", "the doorway", "the open doorway", "the next door", "the nearest door"];
/// Passing an object `{o}` on a side `{s}`.
pub(crate) const PASS_SIDE: &[&str] = &[
    "{m} past {o} on your {s}",
    "keep {o} on your {s}",
    "{m} on with {o} on your {s}",
    "pass {o} on your {s}",
    "go by {o} on the {s}",
    "{m} past {o}, keeping {it} on your {s}",
    "{m} with {o} to your {s}",
    "{m} past {o}, which will be on your {s}",
    "{m} on, passing {o} on the {s}",
    "{m} while keeping {o} to your {s}",
    "brush past {o} on your {s}",
    "{m} past {o} on your {s}-hand side",
    "go by {o} on the {s}-hand side",
];
/// Passing an object `{o}`.
pub(crate) const PASS: &[&str] = &[
    "{m} past {o}",
    "pass {o}",
    "go by {o}",
    "{m} beside {o}",
    "{m} alongside {o}",
    "{m} by {o}",
    "skirt {o}",
    "{m} around {o}",
    "{m} beyond {o}",
    "keep going past {o}",
    "{m} straight past {o}",
    "move past {o}",
    "stride past {o}",
    "{m} just past {o}",
    "slip past {o}",
    "head past {o}",
    "{m} right by {o}",
    "go straight by {o}",
    "{m} on past {o}",
];
/// Passing an object `{a}` (indefinite), said as what will be seen.
pub(crate) const PASS_SEE: &[&str] = &[
    "you will see {a} on your {s}",
    "you will pass {a} on your {s}",
    "there is {a} on your {s}",
    "you should see {a} to your {s}",
    "notice {a} on the {s}",
    "look out for {a} on your {s}",
    "keep an eye out for {a} on your {s}",
    "{a} will be on your {s}",
    "you may notice {a} on your {s}",
    "you might spot {a} on the {s}",
    "watch for {a} on your {s}",
    "you should be able to see {a} on your {s}",
    "on your {s} you will see {a}",
    "to your {s} there will be {a}",
    "you will walk by {a} on the {s}",
    "you will spot {a} on your {s}",
    "{a} is on your {s}",
    "look to your {s} and you will see {a}",
    "glance {s} and you will notice {a}",
    "there should be {a} on your {s}",
    "you will catch sight of {a} on your {s}",
    "on your {s}-hand side is {a}",
];
/// Passing a room `{r}` on a side `{s}` without entering it.
pub(crate) const PASS_ROOM: &[&str] = &[
    "{m} past {r} on your {s}",
    "pass {r} on your {s}",
    "go by {r} on the {s}",
    "ignore {r} on your {s}",
    "do not enter {r} on your {s}",
    "skip {r} to your {s}",
    "keep going past {r}",
    "you will pass {r} on your {s}",
    "{r} will be on your {s}; keep going",
    "{m} past {r} without entering it",
    "pass {r} but do not go in",
    "continue past {r}, leaving it on your {s}",
    "leave {r} on your {s}",
    "do not turn into {r}",
    "bypass {r} on your {s}",
    "walk on past {r}",
    "avoid {r} on your {s}",
    "stay out of {r}",
    "pass by {r} without going in",
    "leave {r} to your {s}",
];
/// Door phrases naming the room `{r}` behind them (objects + rooms).
pub(crate) const PASS_ROOM_DOOR: &[&str] =
    &["{m} past the door to {r} on your {s}", "pass the doorway into {r} on the {s}", "go by the open door of {r}"];

/// Prepositions of nearness for the stop.
pub(crate) const NEAR: &[&str] = &[
    "next to",
    "by",
    "near",
    "beside",
    "close to",
    "right by",
    "just by",
    "right next to",
    "alongside",
    "a step away from",
    "within reach of",
    "at",
    "adjacent to",
    "near to",
    "right beside",
    "immediately next to",
    "just beside",
    "within a step of",
    "up close to",
    "in the vicinity of",
    "in close proximity to",
    "right up by",
    "close beside",
    "very near",
    "just in front of",
];
/// Stopping verbs.
pub(crate) const STOP: &[&str] = &[
    "stop",
    "wait",
    "stand",
    "halt",
    "pause",
    "remain",
    "stay",
    "come to a stop",
    "come to a halt",
    "stop walking",
    "stand still",
    "wait there",
    "park yourself",
    "rest",
    "freeze",
    "linger",
    "settle",
    "hold still",
    "stop moving",
    "hang back",
    "stay put",
    "hold your position",
    "wait patiently",
    "stand by",
    "remain standing",
    "come to rest",
    "cease walking",
    "end your walk",
    "finish up",
    "wait for further instructions",
    "stop and stay",
    "pull up",
    "come to a standstill",
    "stop short",
    "hold up",
    "draw to a halt",
    "finish your walk",
    "conclude your walk",
    "stop completely",
    "remain still",
    "wait quietly",
    "stay still",
    "rest a moment",
    "stop dead",
    "hover",
    "pause briefly",
    "wait calmly",
    "stand quietly",
    "idle",
    "loiter",
    "stop there and wait",
    "remain stationary",
    "stay motionless",
    "stand waiting",
];
/// Stopping by an object `{o}` in a room `{r}`; `{p}` a nearness preposition, `{st}` a stop verb.
pub(crate) const GOAL_ROOM_OBJECT: &[&str] = &[
    "{st} {p} {o} in {r}",
    "{st} in {r} {p} {o}",
    "once in {r}, {st} {p} {o}",
    "your goal is {o} in {r}; {st} {p} {it}",
    "in {r}, {st} {p} {o}",
    "look for {a} in {r} and {st} {p} {it}",
    "you will see {a} in {r}; {st} {p} {it}",
    "enter {r} and {st} {p} {o}",
    "find {o} in {r} and {st} there",
    "the destination is {o} in {r}",
    "head into {r} and {st} {p} {o}",
    "once you reach {r}, {st} {p} {o}",
    "{st} {p} {o} inside {r}",
    "the final spot is {p} {o} in {r}",
    "your journey ends {p} {o} in {r}",
    "the trip ends in {r}, {p} {o}",
];
/// Stopping in a room `{r}`.
pub(crate) const GOAL_ROOM: &[&str] = &[
    "{st} once you are inside {r}",
    "{st} in {r}",
    "{st} just inside {r}",
    "{st} in the middle of {r}",
    "your destination is {r}",
    "you are done once you reach {r}",
    "{st} as soon as you enter {r}",
    "{st} inside {r}",
    "{st} when you reach {r}",
    "{st} after entering {r}",
    "{st} a few steps into {r}",
    "the goal is {r}",
    "{st} there, in {r}",
    "{st} once you have entered {r}",
    "{st} right inside {r}",
    "{st} as you arrive in {r}",
    "{st} upon reaching {r}",
    "{st} when you get into {r}",
    "you will find the goal in {r}",
    "your journey ends in {r}",
    "the trip ends in {r}",
    "{st} in {r}; that is the goal",
    "{st} once you step inside {r}",
    "the final destination is {r}",
];
/// Stopping by an object `{o}`.
pub(crate) const GOAL_OBJECT: &[&str] = &[
    "{st} {p} {o}",
    "{st} when you reach {o}",
    "{st} once you get to {o}",
    "look for {a} and {st} {p} {it}",
    "you will see {a}; {st} {p} {it}",
    "your goal is {o}",
    "find {o} and {st} {p} {it}",
    "{st} as soon as you reach {o}",
    "the destination is right {p} {o}",
    "{st} in front of {o}",
    "{st} directly {p} {o}",
    "locate {o} and {st} {p} {it}",
    "search for {a} and {st} {p} {it}",
    "{st} once {o} is right beside you",
    "head for {o} and {st} there",
    "approach {o} and {st}",
    "the final spot is {p} {o}",
    "{st} there, {p} {o}",
    "end up {p} {o}",
    "the place to {st} is {p} {o}",
    "wait {p} {o} until told otherwise",
    "your journey ends {p} {o}",
    "this is where you stop, {p} {o}",
    "{st} {p} {o} and you are done",
    "{st} {p} {o} and wait for further instructions",
];
/// Stopping between two objects `{o}` and `{o2}`.
pub(crate) const GOAL_BETWEEN: &[&str] =
    &["{st} between {o} and {o2}", "{st} in the space between {o} and {o2}", "{st} halfway between {o} and {o2}"];
/// Stopping with nothing to name.
pub(crate) const GOAL_PLAIN: &[&str] = &[
    "stop there",
    "wait there",
    "stop right there",
    "halt there",
    "stand there and wait",
    "stop and wait",
    "stop right here",
    "that is where you stop",
    "stop at that point",
];

/// Openings of an instruction.
pub(crate) const OPENERS: &[&str] = &[
    "okay,",
    "alright,",
    "ok,",
    "now,",
    "starting here,",
    "from where you are,",
    "from your starting point,",
    "beginning here,",
    "first,",
    "to start,",
    "so,",
    "from here,",
    "right away,",
    "hello,",
    "hi,",
    "hey,",
    "welcome,",
    "let us begin:",
    "here we go:",
    "to begin,",
    "all right,",
    "well,",
    "first of all,",
    "for this one,",
    "ok so,",
    "um,",
    "when you are ready,",
    "if you do not mind,",
    "so then,",
    "okay then,",
    "good morning,",
    "good afternoon,",
    "greetings,",
    "listen,",
    "here goes,",
    "to get there,",
    "for this task,",
    "your task:",
    "directions:",
    "instructions:",
];
/// Politeness before an imperative.
pub(crate) const POLITE: &[&str] = &["please", "kindly", "please just", "please go ahead and", "now please"];
/// Closing remarks.
pub(crate) const CLOSERS: &[&str] = &[
    "that is your destination.",
    "you have arrived.",
    "you are done.",
    "that is it.",
    "this is your goal.",
    "wait there.",
    "stay there.",
    "you have reached the goal.",
    "that is the end of the route.",
    "thanks.",
    "thank you.",
    "thank you very much.",
    "you made it.",
    "that is where you should be.",
    "good job.",
    "done.",
    "cheers.",
    "great.",
    "perfect.",
    "nice work.",
    "well done.",
    "excellent.",
    "mission accomplished.",
    "you are finished.",
    "all done.",
    "that completes the task.",
    "the task is complete.",
    "you should be there now.",
    "wait for me there.",
    "enjoy.",
    "that is all.",
    "congratulations.",
    "awesome.",
    "brilliant.",
    "fantastic.",
    "superb.",
    "wonderful.",
    "terrific.",
    "you have made it.",
    "there you are.",
    "mission complete.",
    "end of instructions.",
    "see you there.",
    "that is the spot.",
    "you have found it.",
    "you are at the destination.",
];
/// Connectives opening a following sentence.
pub(crate) const NEXT: &[&str] = &[
    "then",
    "next,",
    "after that,",
    "afterwards,",
    "from there,",
    "now",
    "at that point,",
    "then simply",
    "after this,",
    "from that point,",
    "following that,",
    "subsequently,",
    "thereafter,",
    "following this,",
    "once that is done,",
    "after doing that,",
    "having done that,",
    "at this stage,",
    "with that done,",
    "soon after,",
    "shortly after,",
    "right after,",
    "moving on,",
    "continuing on,",
    "proceeding,",
    "beyond that,",
    "past that point,",
    "further on,",
    "later,",
    "in turn,",
    "immediately after,",
    "straight after,",
    "once done,",
    "a moment later,",
    "subsequently then,",
    "thereupon,",
    "presently,",
    "meanwhile,",
];
/// Connectives in the middle of a sentence between two imperatives.
pub(crate) const AND: &[&str] = &["and", "and then", ", then", ", and", "and immediately", ", and then", "before you"];
/// Subordinating leads: "once you {clause}, {clause}".
pub(crate) const ONCE: &[&str] = &["once you", "when you", "after you", "as soon as you", "as you", "right after you"];
/// The last sentence's lead.
pub(crate) const FINALLY: &[&str] = &[
    "finally,",
    "lastly,",
    "at last,",
    "in the end,",
    "to finish,",
    "eventually",
    "to wrap up,",
    "ultimately,",
    "at the very end,",
    "for the last part,",
    "as a last step,",
    "last of all,",
    "in closing,",
];

/// Adverbs a movement may take.
pub(crate) const ADVERBS: &[&str] = &[
    "slowly",
    "carefully",
    "quickly",
    "briskly",
    "calmly",
    "casually",
    "gently",
    "directly",
    "steadily",
    "cautiously",
    "leisurely",
    "quietly",
    "normally",
    "confidently",
    "purposefully",
    "at a steady pace",
    "at a normal pace",
    "without stopping",
    "for a moment",
    "for a bit",
    "briefly",
    "smoothly",
    "easily",
    "comfortably",
    "naturally",
    "patiently",
    "deliberately",
    "lightly",
    "softly",
    "silently",
    "swiftly",
    "rapidly",
    "speedily",
    "unhurriedly",
    "with care",
    "in a straight line",
    "in one go",
    "at an easy pace",
    "at a gentle pace",
    "at walking speed",
    "without hesitation",
    "as usual",
    "step by step",
    "straightaway",
];
/// Remarks near the goal.
pub(crate) const HINTS: &[&str] = &[
    "you are almost there",
    "nearly there",
    "not far now",
    "you are close",
    "it is just ahead",
    "you cannot miss it",
    "only a little further",
    "do not go too far",
    "be careful not to overshoot",
    "watch your step",
    "almost done",
    "you are nearly finished",
    "the end is in sight",
    "the goal is very close",
    "it should be easy to spot",
    "you are getting close",
    "it is right there",
    "you are steps away",
    "it is straight in front",
    "just a little more",
    "keep your eyes open",
    "look carefully",
    "you are approaching the goal",
    "stay focused",
    "the goal is within reach",
    "it is only steps away",
];
/// A short path (under 7 m), said at the start.
pub(crate) const SUMMARY_SHORT: &[&str] = &[
    "this is a short walk",
    "it is not far",
    "this will not take long",
    "it is only a short way",
    "this one is quick",
    "the trip is brief",
    "it takes only seconds",
    "the goal is nearby",
    "it is an easy route",
    "the route is simple",
    "this route is straightforward",
];
/// A long path (over 11 m), said at the start.
pub(crate) const SUMMARY_LONG: &[&str] = &[
    "this is a longer walk",
    "it is a bit of a trek",
    "the goal is some distance away",
    "it will take a little while",
    "this is a fairly long route",
    "the journey is longish",
];
/// How many rooms a path crosses (`{n}` a number word), said at the start.
pub(crate) const SUMMARY_ROOMS: &[&str] = &[
    "you will pass through {n} rooms on the way",
    "the route crosses {n} rooms",
    "you go through {n} rooms in total",
    "expect to walk through {n} rooms",
    "the walk takes you through {n} rooms",
];
/// How many turns a path makes (`{n}` a number word), said at the start.
pub(crate) const SUMMARY_TURNS: &[&str] = &[
    "there are {n} turns on the way",
    "you will make {n} turns",
    "expect {n} turns",
    "the route has {n} turns",
    "you need to turn {n} times",
    "the route winds a bit with {n} turns",
    "it is a twisty route with {n} turns",
    "the path zigzags with {n} turns",
];
/// Where the walk starts, `{r}` the start room.
pub(crate) const START_IN: &[&str] = &[
    "you are starting in {r}",
    "you begin in {r}",
    "you start out in {r}",
    "your starting point is {r}",
    "right now you are in {r}",
    "you are currently standing in {r}",
];
/// An object's size against its kind.
pub(crate) const OBJ_TALL: &[&str] = &["tall", "high", "towering"];
/// See [`OBJ_TALL`].
pub(crate) const OBJ_LOW: &[&str] = &["short", "low"];
/// See [`OBJ_TALL`].
pub(crate) const OBJ_WIDE: &[&str] = &["wide", "large", "big", "broad"];
/// See [`OBJ_TALL`].
pub(crate) const OBJ_NARROW: &[&str] = &["narrow", "small", "slim", "little"];

/// Encouragement in the middle of an instruction.
pub(crate) const ENCOURAGE: &[&str] = &[
    "you are doing fine",
    "keep it up",
    "so far so good",
    "easy does it",
    "no rush",
    "take your time",
    "there is no hurry",
    "steady now",
    "good, keep going",
    "you are on the right track",
    "stay alert",
    "so far, so good",
    "that part is simple",
];
/// Cautions in the middle of an instruction.
pub(crate) const CAUTION: &[&str] = &[
    "be careful",
    "careful here",
    "mind the corner",
    "watch out for the furniture",
    "mind your step",
    "avoid bumping into anything",
    "stay clear of the furniture",
    "do not rush this part",
    "pay attention here",
    "look around as you go",
];
/// Adjectives of a room with no furniture.
pub(crate) const EMPTY: &[&str] = &["empty", "bare", "unfurnished", "vacant", "deserted", "clear", "sparse", "barren"];
/// Adjectives of a room without windows.
pub(crate) const WINDOWLESS: &[&str] = &["windowless", "dim", "enclosed", "interior", "dark", "gloomy", "shadowy"];

/// Turn angles that may be said in degrees, with their words.
pub(crate) const DEGREES: &[(f64, &str)] = &[
    (30.0, "thirty"),
    (45.0, "forty-five"),
    (60.0, "sixty"),
    (90.0, "ninety"),
    (120.0, "one hundred and twenty"),
    (135.0, "one hundred and thirty-five"),
    (150.0, "one hundred and fifty"),
    (180.0, "one hundred and eighty"),
];
/// Turns said in degrees: `{n}` the angle's words, `{s}` the side.
pub(crate) const TURN_DEGREES: &[&str] = &[
    "turn about {n} degrees {s}",
    "rotate roughly {n} degrees to the {s}",
    "turn {n} degrees to your {s}",
    "swivel around {n} degrees {s}",
    "pivot approximately {n} degrees to the {s}",
];
/// Distance templates with digits (`{n}` a number in digits).
pub(crate) const METRES_DIGITS: &[&str] =
    &["about {n} metres", "roughly {n} m", "around {n} meters", "{n} steps", "about {n} feet"];
/// The digits a distance may take.
pub(crate) const DIGITS: &[&str] = &[
    "0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "10", "11", "12", "13", "14", "15", "16", "17", "18", "19", "20",
];
/// Leaving the start room without naming it (objects-only style).
pub(crate) const EXIT_GENERIC: &[&str] = &[
    "leave the room you are in",
    "exit your current room",
    "get out of the starting room",
    "{m} out of this room",
    "step out of the room",
    "walk out of the room you start in",
];
/// Crossing the start room without naming it (objects-only style).
pub(crate) const ACROSS_GENERIC: &[&str] =
    &["cross the room", "{m} across this room", "{m} to the other side of the room", "{m} through the room"];
/// Entering a room without naming it (objects-only style).
pub(crate) const ENTER_GENERIC: &[&str] = &[
    "enter the next room",
    "{m} into the adjoining room",
    "go into the neighbouring room",
    "step into the adjacent room",
    "continue into the next space",
    "{m} into the connecting room",
    "you will come into another room",
    "carry on into the neighboring room",
];
/// Where a furnishing stands, by the catalogue's placement.
pub(crate) const AGAINST_WALL: &[&str] = &["against the wall", "along the wall", "pushed up against the wall"];
/// See [`AGAINST_WALL`].
pub(crate) const ON_WALL: &[&str] = &["on the wall", "hanging on the wall", "mounted on the wall"];
/// See [`AGAINST_WALL`].
pub(crate) const FREE_STANDING: &[&str] = &["standing on its own", "out in the open", "standing freely"];
/// Confirming the goal by its object `{a}` (indefinite) or room `{r}`.
pub(crate) const CONFIRM_OBJECT: &[&str] = &[
    "if you see {a}, you are in the right place",
    "you should be able to see {a} from there",
    "you will know you are there when you see {a}",
    "{a} should be right beside you",
];
/// See [`CONFIRM_OBJECT`].
pub(crate) const CONFIRM_ROOM: &[&str] = &[
    "if you are in {r}, you are in the right place",
    "you should now be standing in {r}",
    "make sure you are inside {r}",
    "you will know you are there once you are in {r}",
];
/// How long the walk takes at a walking pace (`{n}` seconds).
pub(crate) const SUMMARY_TIME: &[&str] =
    &["the walk takes about {n} seconds", "it should take roughly {n} seconds", "this takes around {n} seconds"];

/// Every template table, for [`super::vocabulary`].
pub(crate) const TABLES: &[&[&str]] = &[
    COLOURS,
    SMALL,
    LARGE,
    LONG,
    ORDINALS,
    LAST,
    NUMBERS,
    SIDES,
    FEW_STEPS,
    METRES,
    FEET,
    STEPS,
    MOVE,
    FORWARD,
    FORWARD_DISTANCE,
    TURN,
    SLIGHT,
    AROUND,
    TURN_AT,
    TURN_AT_FRONT,
    EXIT,
    ACROSS,
    ENTER,
    ENTER_STATE,
    ENTER_LEAD,
    UNTIL_ROOM,
    THROUGH_DOOR,
    THROUGH_DOOR_INTO,
    DOOR_ORDINAL,
    DOOR_SIDE,
    DOOR_AHEAD,
    DOOR_PLAIN,
    OPENING_INTO,
    OPENING_SIDE_INTO,
    OPENING_AHEAD_INTO,
    ROOM_NEXT_TO,
    BRIEF,
    PASS_SIDE,
    PASS,
    PASS_SEE,
    PASS_ROOM,
    PASS_ROOM_DOOR,
    NEAR,
    STOP,
    GOAL_ROOM_OBJECT,
    GOAL_ROOM,
    GOAL_OBJECT,
    GOAL_BETWEEN,
    GOAL_PLAIN,
    OPENERS,
    POLITE,
    CLOSERS,
    NEXT,
    AND,
    ONCE,
    FINALLY,
    ARTICLES,
    REVERIE_GOAL,
    ADVERBS,
    HINTS,
    SUMMARY_SHORT,
    SUMMARY_LONG,
    SUMMARY_ROOMS,
    SUMMARY_TURNS,
    START_IN,
    OBJ_TALL,
    OBJ_LOW,
    OBJ_WIDE,
    OBJ_NARROW,
    ENCOURAGE,
    CAUTION,
    EMPTY,
    WINDOWLESS,
    TURN_DEGREES,
    METRES_DIGITS,
    DIGITS,
    EXIT_GENERIC,
    ACROSS_GENERIC,
    ENTER_GENERIC,
    AGAINST_WALL,
    ON_WALL,
    FREE_STANDING,
    CONFIRM_OBJECT,
    CONFIRM_ROOM,
    SUMMARY_TIME,
];

/// Articles and pronouns the realiser puts before or for names.
pub(crate) const ARTICLES: &[&str] = &["the", "a", "an", "some", "it", "them"];

/// How a named room relates to its neighbour (`{r}` the room, `{r2}` the neighbour, which shares a door with it).
pub(crate) const ROOM_NEXT_TO: &[&str] =
    &["{r} next to {r2}", "{r} beside {r2}", "{r} adjoining {r2}", "{r} off {r2}", "{r} connected to {r2}"];

/// Rooms-only style: entering the `{n}`-th room on side `{s}`, which is `{r}`.
pub(crate) const OPENING_INTO: &[&str] = &[
    "take the {n} opening on your {s} into {r}",
    "enter the {n} room on your {s}, {r}",
    "go into the {n} room on the {s}, which is {r}",
    "turn into the {n} room to your {s}, {r}",
    "{m} through the {n} opening on the {s} into {r}",
    "take the {n} {s} into {r}",
    "take the {n} {s}, which leads into {r}",
];
/// Rooms-only style: entering the only room on side `{s}`, which is `{r}`.
pub(crate) const OPENING_SIDE_INTO: &[&str] =
    &["enter the room on your {s}, {r}", "go into {r} on your {s}", "turn into {r} to the {s}"];
/// Rooms-only style: entering the room ahead, `{r}`.
pub(crate) const OPENING_AHEAD_INTO: &[&str] =
    &["go straight into {r} ahead", "enter {r} in front of you", "{m} ahead into {r}"];

/// One-sentence instructions: the goal room `{r}` and the object `{o}` to stop by.
pub(crate) const BRIEF: &[&str] = &[
    "go to {r} and {st} {p} {o}",
    "head to {r} and {st} {p} {o}",
    "walk into {r} and {st} {p} {o}",
    "make your way to {r} and {st} {p} {o}",
    "find {o} in {r} and {st} {p} {it}",
    "{st} {p} {o} in {r}",
    "get to {r} and wait {p} {o}",
    "go into {r}; {st} {p} {o}",
    "the goal is {o} in {r}",
    "navigate to {o} in {r}",
];

/// REVERIE-style goals: `{v}` the action (from the catalogue), `{o}` the object, `{r}` its room.
pub(crate) const REVERIE_GOAL: &[&str] = &[
    "go to {r} and {v} {o}",
    "{v} {o} in {r}",
    "please {v} {o} that is in {r}",
    "enter {r} and {v} {o} there",
    "in {r}, {v} {o}",
    "find {o} in {r} and {v} {it}",
    "could you {v} {o} in {r}",
    "head to {r} to {v} {o}",
];
