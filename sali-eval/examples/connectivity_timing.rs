//! Wall time of reading every `<scan>_connectivity.json` of a directory from memory: the schema-specific fast reader
//! against the serde_json fallback, alternating, plus whole graph loads (`ScanGraph::from_json_bytes`) and serde_json
//! over every field (`ViewpointRecord`, as `connectivity::read_records` parses).
//!
//! `cargo run --release -p sali-eval --example connectivity_timing -- [DIR] [ROUNDS]`
//! (DIR defaults to `$SALI_SHARED/data/matterport/connectivity`, ROUNDS to 15).

use std::path::{Path, PathBuf};
use std::time::Instant;

use sali_eval::connectivity::{fast_reader_fields, serde_reader_fields};
use sali_eval::{ScanGraph, ViewpointRecord};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().map(PathBuf::from).unwrap_or_else(|| {
        let shared = std::env::var_os("SALI_SHARED").map_or_else(|| PathBuf::from("../shared"), PathBuf::from);
        shared.join("data/matterport/connectivity")
    });
    let rounds: usize = args.next().map_or(Ok(15), |r| r.parse())?;
    let mut files = Vec::new();
    for entry in std::fs::read_dir(&dir)? {
        let path = entry?.path();
        if path.to_str().is_some_and(|p| p.ends_with("_connectivity.json")) {
            files.push((std::fs::read(&path)?, path));
        }
    }
    files.sort_by(|a, b| a.1.cmp(&b.1));
    let megabytes = files.iter().map(|(b, _)| b.len()).sum::<usize>() as f64 / 1e6;
    let declined = files.iter().filter(|(b, _)| fast_reader_fields(b).is_none()).count();
    println!("{} files, {megabytes:.1} MB, {declined} declined by the fast reader", files.len());

    let time = |f: &dyn Fn(&[u8], &Path) -> usize| {
        let start = Instant::now();
        let n: usize = files.iter().map(|(b, p)| f(b, p)).sum();
        (start.elapsed().as_secs_f64() * 1e3, n)
    };
    type Pass<'a> = &'a dyn Fn(&[u8], &Path) -> usize;
    let fast: Pass = &|b, _| fast_reader_fields(b).map_or(0, |r| r.len());
    let serde: Pass = &|b, _| serde_reader_fields(b).map_or(0, |r| r.len());
    let load: Pass = &|b, p| ScanGraph::from_json_bytes("scan", p, b).map_or(0, |g| g.len());
    let every_field: Pass = &|b, _| serde_json::from_slice::<Vec<ViewpointRecord>>(b).map_or(0, |r| r.len());
    let (mut t_fast, mut t_serde, mut t_load, mut t_every) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for round in 0..rounds {
        // Alternate the order so that neither reader always runs first after the other.
        let pair = if round % 2 == 0 { [fast, serde] } else { [serde, fast] };
        let (a, na) = time(pair[0]);
        let (b, nb) = time(pair[1]);
        assert_eq!(na, nb, "the readers disagree on the number of records");
        if round % 2 == 0 {
            t_fast.push(a);
            t_serde.push(b);
        } else {
            t_serde.push(a);
            t_fast.push(b);
        }
        t_load.push(time(load).0);
        t_every.push(time(every_field).0);
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[0], v[v.len() / 2])
    };
    let (fast_min, fast_med) = stats(&mut t_fast);
    let (serde_min, serde_med) = stats(&mut t_serde);
    let (load_min, load_med) = stats(&mut t_load);
    let (every_min, every_med) = stats(&mut t_every);
    println!("| pass over all files | min ms | median ms |");
    println!("|---|---:|---:|");
    println!("| fast reader | {fast_min:.1} | {fast_med:.1} |");
    println!("| serde_json fallback | {serde_min:.1} | {serde_med:.1} |");
    println!("| graph load (fast reader + graph) | {load_min:.1} | {load_med:.1} |");
    println!("| serde_json, every field (`ViewpointRecord`) | {every_min:.1} | {every_med:.1} |");
    println!("serde / fast: {:.2}× by minima, {:.2}× by medians", serde_min / fast_min, serde_med / fast_med);
    Ok(())
}
