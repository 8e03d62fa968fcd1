//! Floor-plan statistics of generated houses: how far the room-adjacency priors show in the doors (lift of every
//! room-type pair over independence, the mutual information between a room's type and its neighbours' types), next
//! to a control with room types shuffled within each house, and how strongly ensemble objects predict each other.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::adjacency::{Affinity, affinity};
use crate::house::House;
use crate::priors::{ENSEMBLES, RoomType};

/// One unordered pair of room types over a set of houses.
#[derive(Debug, Clone, PartialEq)]
pub struct PairLift {
    /// The pair, in [`RoomType::ALL`] order.
    pub rooms: [RoomType; 2],
    /// Its prior.
    pub affinity: Affinity,
    /// Doors joining rooms of these types.
    pub doors: usize,
    /// Doors expected if door ends were paired independently of type.
    pub expected: f64,
    /// `doors / expected` (observed over expected).
    pub lift: f64,
    /// The same lift with room types shuffled within each house (mean over the control's shuffles).
    pub control_lift: f64,
}

/// Door-adjacency statistics of a set of houses.
#[derive(Debug, Clone, PartialEq)]
pub struct AdjacencyStats {
    /// Houses counted.
    pub houses: usize,
    /// Doors counted.
    pub doors: usize,
    /// Every pair that has doors or expected doors, most doors first.
    pub pairs: Vec<PairLift>,
    /// Mutual information between a room's type and a door neighbour's type, bits.
    pub mutual_information_bits: f64,
    /// The same with room types shuffled within each house (mean over the control's shuffles).
    pub control_mutual_information_bits: f64,
}

/// Shuffles averaged in the control.
const CONTROL_SHUFFLES: usize = 20;

/// Door counts per unordered type pair, from per-house room types.
fn pair_counts(houses: &[House], types: &[Vec<RoomType>]) -> BTreeMap<(usize, usize), usize> {
    let mut counts = BTreeMap::new();
    for (house, types) in houses.iter().zip(types) {
        for door in &house.doors {
            let [a, b] = door.rooms.map(|r| types[r as usize].index());
            *counts.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    counts
}

/// Lift of every pair: observed doors over `D · p(a) · p(b)` (× 2 for a ≠ b), with p the share of door ends.
fn lifts(counts: &BTreeMap<(usize, usize), usize>) -> BTreeMap<(usize, usize), (f64, f64)> {
    let n = RoomType::ALL.len();
    let doors: usize = counts.values().sum();
    let mut ends = vec![0usize; n];
    for (&(a, b), &c) in counts {
        ends[a] += c;
        ends[b] += c;
    }
    let mut out = BTreeMap::new();
    for a in 0..n {
        for b in a..n {
            let p = |t: usize| ends[t] as f64 / (2 * doors).max(1) as f64;
            let expected = doors as f64 * p(a) * p(b) * if a == b { 1.0 } else { 2.0 };
            let observed = counts.get(&(a, b)).copied().unwrap_or(0) as f64;
            if expected > 0.0 || observed > 0.0 {
                out.insert((a, b), (expected, if expected > 0.0 { observed / expected } else { f64::INFINITY }));
            }
        }
    }
    out
}

/// Mutual information of (room type, neighbour type) over both ends of every door, bits.
fn mutual_information(counts: &BTreeMap<(usize, usize), usize>) -> f64 {
    let n = RoomType::ALL.len();
    let mut joint = vec![vec![0.0f64; n]; n];
    for (&(a, b), &c) in counts {
        joint[a][b] += c as f64;
        joint[b][a] += c as f64;
    }
    let total: f64 = joint.iter().flatten().sum();
    if total == 0.0 {
        return 0.0;
    }
    let marginal: Vec<f64> = joint.iter().map(|row| row.iter().sum::<f64>() / total).collect();
    let mut mi = 0.0;
    for a in 0..n {
        for b in 0..n {
            let p = joint[a][b] / total;
            if p > 0.0 {
                mi += p * (p / (marginal[a] * marginal[b])).log2();
            }
        }
    }
    mi
}

impl AdjacencyStats {
    /// The statistics of `houses`; `seed` drives the control's shuffles.
    pub fn compute(houses: &[House], seed: u64) -> Self {
        let types: Vec<Vec<RoomType>> = houses.iter().map(|h| h.rooms.iter().map(|r| r.room_type).collect()).collect();
        let counts = pair_counts(houses, &types);
        let observed = lifts(&counts);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut control_lift: BTreeMap<(usize, usize), f64> = BTreeMap::new();
        let mut control_mi = 0.0;
        for _ in 0..CONTROL_SHUFFLES {
            let mut shuffled = types.clone();
            for t in &mut shuffled {
                t.shuffle(&mut rng);
            }
            let c = pair_counts(houses, &shuffled);
            control_mi += mutual_information(&c) / CONTROL_SHUFFLES as f64;
            for (pair, (_, lift)) in lifts(&c) {
                if lift.is_finite() {
                    *control_lift.entry(pair).or_insert(0.0) += lift / CONTROL_SHUFFLES as f64;
                }
            }
        }
        let mut pairs: Vec<PairLift> = observed
            .iter()
            .map(|(&(a, b), &(expected, lift))| {
                let rooms = [RoomType::ALL[a], RoomType::ALL[b]];
                PairLift {
                    rooms,
                    affinity: affinity(rooms[0], rooms[1]),
                    doors: counts.get(&(a, b)).copied().unwrap_or(0),
                    expected,
                    lift,
                    control_lift: control_lift.get(&(a, b)).copied().unwrap_or(0.0),
                }
            })
            .collect();
        pairs.sort_by(|x, y| y.doors.cmp(&x.doors).then(y.expected.total_cmp(&x.expected)));
        AdjacencyStats {
            houses: houses.len(),
            doors: counts.values().sum(),
            pairs,
            mutual_information_bits: mutual_information(&counts),
            control_mutual_information_bits: control_mi,
        }
    }

    /// Pooled lift of the pairs of one affinity: their doors over their expected doors.
    pub fn pooled_lift(&self, affinity: Affinity) -> f64 {
        let (doors, expected) = self
            .pairs
            .iter()
            .filter(|p| p.affinity == affinity)
            .fold((0.0, 0.0), |(d, e), p| (d + p.doors as f64, e + p.expected));
        if expected > 0.0 { doors / expected } else { f64::NAN }
    }

    /// A markdown report: the summary by affinity, then every pair.
    pub fn markdown(&self) -> String {
        let mut out = format!(
            "Door adjacency over {} houses, {} doors (lift = observed / expected under independence; control = room \
             types shuffled within each house, mean of {CONTROL_SHUFFLES} shuffles)\n\n",
            self.houses, self.doors
        );
        out.push_str(&format!(
            "mutual information between a room's type and its neighbours' types: {:.3} bits (control {:.3} bits)\n\n",
            self.mutual_information_bits, self.control_mutual_information_bits
        ));
        out.push_str("| affinity | pairs | doors | expected | pooled lift | min lift | max lift |\n");
        out.push_str("|---|---:|---:|---:|---:|---:|---:|\n");
        for affinity in [Affinity::Related, Affinity::Common, Affinity::Neutral, Affinity::Rare, Affinity::Excluded] {
            let rows: Vec<&PairLift> = self.pairs.iter().filter(|p| p.affinity == affinity).collect();
            let lifts = rows.iter().map(|p| p.lift).filter(|l| l.is_finite());
            let min = lifts.clone().fold(f64::INFINITY, f64::min);
            let max = lifts.fold(f64::NEG_INFINITY, f64::max);
            out.push_str(&format!(
                "| {} | {} | {} | {:.1} | {:.2} | {:.2} | {:.2} |\n",
                affinity.name(),
                rows.len(),
                rows.iter().map(|p| p.doors).sum::<usize>(),
                rows.iter().map(|p| p.expected).sum::<f64>(),
                self.pooled_lift(affinity),
                min,
                max
            ));
        }
        out.push_str(
            "\n| rooms | affinity | doors | expected | lift | control lift |\n|---|---|---:|---:|---:|---:|\n",
        );
        for p in &self.pairs {
            out.push_str(&format!(
                "| {} – {} | {} | {} | {:.1} | {:.2} | {:.2} |\n",
                p.rooms[0].name(),
                p.rooms[1].name(),
                p.affinity.name(),
                p.doors,
                p.expected,
                p.lift,
                p.control_lift
            ));
        }
        out
    }
}

/// How strongly one ensemble member predicts another in rooms of the ensemble's type.
#[derive(Debug, Clone, PartialEq)]
pub struct Cooccurrence {
    /// The room type.
    pub room: RoomType,
    /// The object seen.
    pub given: &'static str,
    /// The object predicted.
    pub object: &'static str,
    /// P(object | given) over rooms of this type.
    pub with: f64,
    /// P(object | no given).
    pub without: f64,
    /// Rooms of this type counted.
    pub rooms: usize,
}

/// For every ensemble, each other member given its second member (the first, the room's defining piece, is nearly
/// always there, so it predicts little).
pub fn cooccurrence(houses: &[House]) -> Vec<Cooccurrence> {
    let mut out = Vec::new();
    for e in ENSEMBLES {
        let Some(&given) = e.objects.get(1) else { continue };
        for &object in e.objects.iter().filter(|&&o| o != given) {
            let (mut with, mut with_hit, mut without, mut without_hit) = (0usize, 0usize, 0usize, 0usize);
            for h in houses {
                for room in h.rooms.iter().filter(|r| r.room_type == e.room) {
                    let has = |name: &str| h.objects.iter().any(|o| o.room == room.id && o.name == name);
                    if has(given) {
                        with += 1;
                        with_hit += usize::from(has(object));
                    } else {
                        without += 1;
                        without_hit += usize::from(has(object));
                    }
                }
            }
            let rate = |hit: usize, n: usize| if n > 0 { hit as f64 / n as f64 } else { f64::NAN };
            out.push(Cooccurrence {
                room: e.room,
                given,
                object,
                with: rate(with_hit, with),
                without: rate(without_hit, without),
                rooms: with + without,
            });
        }
    }
    out
}

/// A markdown table of [`cooccurrence`].
pub fn cooccurrence_markdown(rows: &[Cooccurrence]) -> String {
    let mut out =
        String::from("| room | seen | predicted | P(predicted given seen) | P(predicted given not seen) | rooms |\n");
    out.push_str("|---|---|---|---:|---:|---:|\n");
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} | {:.2} | {:.2} | {} |\n",
            r.room.name(),
            r.given,
            r.object,
            r.with,
            r.without,
            r.rooms
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::house::HouseConfig;

    fn houses(n: u64, config: &HouseConfig) -> Vec<House> {
        (0..n).filter_map(|s| House::generate("StatsScan01", s, config).ok()).collect()
    }

    #[test]
    fn the_control_has_no_structure_and_the_world_does() {
        let hs = houses(40, &HouseConfig::matterport());
        let stats = AdjacencyStats::compute(&hs, 1);
        assert!(stats.doors > 500, "{} doors", stats.doors);
        assert!(stats.pooled_lift(Affinity::Related) >= 2.0, "{}", stats.markdown());
        assert!(stats.pooled_lift(Affinity::Excluded) <= 0.5, "{}", stats.markdown());
        assert!(stats.mutual_information_bits > 2.0 * stats.control_mutual_information_bits, "{}", stats.markdown());
        // The control's pooled lift of the related pairs is near 1 (no type structure left).
        let control: f64 = {
            let related: Vec<&PairLift> = stats.pairs.iter().filter(|p| p.affinity == Affinity::Related).collect();
            let e: f64 = related.iter().map(|p| p.expected).sum();
            related.iter().map(|p| p.control_lift * p.expected).sum::<f64>() / e
        };
        assert!((0.6..1.5).contains(&control), "control lift of related pairs {control}");
    }

    #[test]
    fn lift_of_a_hand_counted_table() {
        // Two doors a–b and one door a–a: ends a = 4, b = 2 of 6; expected a–b = 3 · (4/6) · (2/6) · 2 = 4/3.
        let counts = BTreeMap::from([((0, 1), 2), ((0, 0), 1)]);
        let l = lifts(&counts);
        assert!((l[&(0, 1)].0 - 4.0 / 3.0).abs() < 1e-12);
        assert!((l[&(0, 1)].1 - 1.5).abs() < 1e-12);
        assert!((l[&(0, 0)].1 - 1.0 / (3.0 * 4.0 / 9.0)).abs() < 1e-12);
        // Independent types carry no information; a perfect pairing carries all of it.
        assert!(mutual_information(&BTreeMap::from([((0, 0), 1), ((0, 1), 2), ((1, 1), 1)])).abs() < 1e-12);
        assert!((mutual_information(&BTreeMap::from([((0, 1), 5)])) - 1.0).abs() < 1e-12);
    }
}
