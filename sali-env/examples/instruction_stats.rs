//! Instruction statistics of a generated world, without writing it:
//! `cargo run --release -p sali-env --example instruction_stats -- [train houses] [seed] [samples]`.
//!
//! Prints the vocabulary size, the mean and standard deviation of words per instruction, the shares of the paper's
//! S1/S2/S3 subsets, and a few sample instructions.

use std::collections::BTreeSet;

use sali_env::world::{World, WorldConfig};
use sali_eval::subsets::{Subset, classify};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let houses: usize = args.next().map_or(Ok(100), |a| a.parse())?;
    let seed: u64 = args.next().map_or(Ok(0), |a| a.parse())?;
    let samples: usize = args.next().map_or(Ok(10), |a| a.parse())?;
    let config = WorldConfig {
        seed,
        train_houses: houses,
        val_unseen_houses: houses.div_ceil(10),
        test_houses: houses.div_ceil(10),
        ..WorldConfig::default()
    };
    let world = World::generate(&config)?;
    let texts: Vec<&String> = world.r2r.values().flatten().flat_map(|e| &e.instructions).collect();
    let lengths: Vec<f64> = texts.iter().map(|t| t.split_whitespace().count() as f64).collect();
    let n = lengths.len().max(1) as f64;
    let mean = lengths.iter().sum::<f64>() / n;
    let std = (lengths.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n).sqrt();
    let words: BTreeSet<String> = texts
        .iter()
        .flat_map(|t| t.split(|c: char| !c.is_alphanumeric() && c != '\'').filter(|w| !w.is_empty()))
        .map(str::to_lowercase)
        .collect();
    let mut subsets = [0usize; 3];
    for t in &texts {
        for s in classify(t) {
            subsets[Subset::ALL.iter().position(|&x| x == s).unwrap_or(0)] += 1;
        }
    }
    let mut sorted = lengths.clone();
    sorted.sort_by(f64::total_cmp);
    let q = |p: f64| sorted.get(((sorted.len() as f64 - 1.0) * p) as usize).copied().unwrap_or(0.0);
    println!("houses {} (train {houses}), instructions {}", world.houses.len(), texts.len());
    println!("vocabulary {} (grammar {})", words.len(), sali_env::language::vocabulary().len());
    println!(
        "words per instruction: mean {mean:.1} std {std:.1}; p10 {} p50 {} p90 {} max {}",
        q(0.1),
        q(0.5),
        q(0.9),
        q(1.0)
    );
    println!("S1 {:.3} S2 {:.3} S3 {:.3}", subsets[0] as f64 / n, subsets[1] as f64 / n, subsets[2] as f64 / n);
    let step = (texts.len() / samples.max(1)).max(1);
    for t in texts.iter().step_by(step).take(samples) {
        println!("- {t}");
    }
    Ok(())
}
