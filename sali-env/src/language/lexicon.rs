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
pub(crate) const SMALL: &[&str] = &["small", "little", "tiny", "compact", "modest", "cosy", "snug", "cramped"];
/// Adjectives of a room larger than most of its type.
pub(crate) const LARGE: &[&str] = &["large", "big", "spacious", "roomy", "huge", "generous", "sizeable", "grand"];
/// Adjectives of an elongated room.
pub(crate) const LONG: &[&str] = &["long", "narrow", "elongated", "lengthy", "skinny", "slim"];

/// Ordinals of doors and rooms counted along the walk.
pub(crate) const ORDINALS: &[&str] = &["first", "second", "third", "fourth"];
/// The last of a side.
pub(crate) const LAST: &[&str] = &["last", "final", "farthest"];
/// Number words for distances.
pub(crate) const NUMBERS: &[&str] = &[
    "zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve",
    "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen", "nineteen", "twenty",
];
/// Sides.
pub(crate) const SIDES: &[&str] = &["left", "right"];

/// Distances shorter than two metres.
pub(crate) const FEW_STEPS: &[&str] =
    &["a few steps", "a couple of steps", "a short distance", "a little way", "a step or two", "a few paces"];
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
];
/// Turns at a landmark: `{t}` a turn clause, `{o}` the landmark.
pub(crate) const TURN_AT: &[&str] = &[
    "{t} at {o}",
    "{t} by {o}",
    "{t} when you reach {o}",
    "{t} once you get to {o}",
    "{t} as you come to {o}",
    "{t} just before {o}",
    "{t} right at {o}",
    "{t} beside {o}",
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
pub(crate) const DOOR_PLAIN: &[&str] = &["the door", "the doorway", "the open doorway", "the next door", "the nearest door"];
/// Passing an object `{o}` on a side `{s}`.
pub(crate) const PASS_SIDE: &[&str] = &[
    "{m} past {o} on your {s}",
    "keep {o} on your {s}",
    "{m} on with {o} on your {s}",
    "pass {o} on your {s}",
    "go by {o} on the {s}",
    "{m} past {o}, keeping {it} on your {s}",
    "{m} with {o} to your {s}",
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
];
/// Stopping between two objects `{o}` and `{o2}`.
pub(crate) const GOAL_BETWEEN: &[&str] =
    &["{st} between {o} and {o2}", "{st} in the space between {o} and {o2}", "{st} halfway between {o} and {o2}"];
/// Stopping with nothing to name.
pub(crate) const GOAL_PLAIN: &[&str] =
    &["stop there", "wait there", "stop right there", "halt there", "stand there and wait", "stop and wait"];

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
];
/// Politeness before an imperative.
pub(crate) const POLITE: &[&str] = &["please", "kindly", "please just", "please go ahead and"];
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
];
/// Connectives in the middle of a sentence between two imperatives.
pub(crate) const AND: &[&str] = &["and", "and then", ", then", ", and", "and immediately", ", and then", "before you"];
/// Subordinating leads: "once you {clause}, {clause}".
pub(crate) const ONCE: &[&str] = &["once you", "when you", "after you", "as soon as you", "as you", "right after you"];
/// The last sentence's lead.
pub(crate) const FINALLY: &[&str] = &["finally,", "lastly,", "at last,", "in the end,", "to finish,", "eventually"];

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
