//! `cargo xtask fuzz [TARGET] [--runs N]`: run the cargo-fuzz targets of `fuzz/` (nightly) from seed corpora.
//!
//! Each target's corpus (`fuzz/corpus/<target>`, not committed) is seeded from the committed fixtures, from small
//! files written here (PNGs, a tiny model's safetensors, a config) and from `fuzz/seeds/` and `fuzz/regressions/`
//! (inputs that once crashed a reader; the reader's own tests replay them in the normal suite, e.g.
//! `sali-policy/tests/convert.rs` for `fuzz/regressions/checkpoint`). The targets are built without a
//! sanitizer (`unsafe` is denied workspace-wide; the two allowed blocks, a weights mmap and a prefetch hint, touch no
//! parsed input), so what is left to find is panics, overflows with debug assertions on, hangs and allocations, under
//! libFuzzer's memory and time limits.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};

/// Flags of `cargo xtask fuzz`.
#[derive(Debug, clap::Args)]
pub struct FuzzArgs {
    /// One target (default: every target, one after the other).
    pub target: Option<String>,
    /// Executions per target.
    #[arg(long, default_value_t = 1_000_000)]
    pub runs: u64,
    /// Wall-clock limit per target in seconds (0: none); libFuzzer then stops early and the table says so.
    #[arg(long, default_value_t = 0)]
    pub max_seconds: u64,
    /// Only list the targets.
    #[arg(long)]
    pub list: bool,
}

/// A fuzz target: its name (the file under `fuzz/fuzz_targets/`), its inputs' largest length, and what it reads.
struct Target {
    name: &'static str,
    max_len: usize,
    reads: &'static str,
}

/// Every target of `fuzz/Cargo.toml`.
const TARGETS: &[Target] = &[
    Target { name: "connectivity", max_len: 65_536, reads: "connectivity JSON: fast reader, serde fallback, graph" },
    Target { name: "connectivity_diff", max_len: 65_536, reads: "fast connectivity reader vs serde fallback" },
    Target { name: "r2r", max_len: 32_768, reads: "R2R annotations" },
    Target { name: "reverie", max_len: 32_768, reads: "REVERIE annotations" },
    Target { name: "bboxes", max_len: 16_384, reads: "REVERIE BBoxes.json" },
    Target { name: "submission", max_len: 16_384, reads: "submissions, standard and segments forms" },
    Target { name: "submission_diff", max_len: 16_384, reads: "fast submission reader vs serde_json alone" },
    Target { name: "submission_eval", max_len: 16_384, reads: "submissions scored on fixtures/tiny" },
    Target { name: "house", max_len: 32_768, reads: "house JSON (world houses/<scan>.json)" },
    Target { name: "world_records", max_len: 65_536, reads: "full connectivity records (world reader)" },
    Target { name: "weights", max_len: 1 << 20, reads: "safetensors via Weights + each model's load" },
    Target { name: "imagine_weights", max_len: 1 << 20, reads: "safetensors via each imagination model's load" },
    Target { name: "features", max_len: 16_384, reads: "per-world feature files (FeatureFile, every lookup)" },
    Target { name: "checkpoint", max_len: 16_384, reads: ".pt checkpoint (zip + pickle)" },
    Target { name: "png", max_len: 16_384, reads: "panorama PNGs (sali-projector RGB, depth, semantics)" },
    Target { name: "panorama", max_len: 16_384, reads: "panorama PNGs (sali-env disk source)" },
    Target { name: "config", max_len: 4_096, reads: "DUET config.json" },
    Target { name: "vocab", max_len: 16_384, reads: "WordPiece vocab.txt" },
];

pub fn run(args: &FuzzArgs) -> anyhow::Result<()> {
    if args.list {
        for t in TARGETS {
            println!("{:<18} {}", t.name, t.reads);
        }
        return Ok(());
    }
    let targets: Vec<&Target> = match &args.target {
        Some(name) => match TARGETS.iter().find(|t| t.name == name) {
            Some(t) => vec![t],
            None => bail!("no fuzz target {name:?} (cargo xtask fuzz --list)"),
        },
        None => TARGETS.iter().collect(),
    };
    if args.runs == 0 {
        bail!("--runs 0 asks for no execution");
    }
    let root = crate::project_root();
    let fuzz_dir = root.join("fuzz");
    println!("| target | reads | executions | seconds | result |");
    println!("|---|---|---:|---:|---|");
    let mut failed = vec![];
    for t in targets {
        let corpus = fuzz_dir.join("corpus").join(t.name);
        std::fs::create_dir_all(&corpus).with_context(|| format!("creating {}", corpus.display()))?;
        seed(t.name, &root, &corpus).with_context(|| format!("seeding {}", t.name))?;
        let started = Instant::now();
        let mut cmd = Command::new("cargo");
        cmd.current_dir(&fuzz_dir)
            .args(["+nightly", "fuzz", "run", "--sanitizer", "none", "--debug-assertions", "--release", t.name])
            .arg(&corpus)
            .arg("--")
            .arg(format!("-runs={}", args.runs))
            .arg(format!("-max_len={}", t.max_len))
            .args(["-rss_limit_mb=2048", "-malloc_limit_mb=1024", "-timeout=10", "-print_final_stats=1"]);
        if args.max_seconds > 0 {
            cmd.arg(format!("-max_total_time={}", args.max_seconds));
        }
        let output = cmd.output().context("running cargo +nightly fuzz (cargo install cargo-fuzz)")?;
        let seconds = started.elapsed().as_secs_f64();
        let log = String::from_utf8_lossy(&output.stderr);
        let log_path = fuzz_dir.join("corpus").join(format!("{}.log", t.name));
        std::fs::write(&log_path, log.as_bytes()).with_context(|| format!("writing {}", log_path.display()))?;
        let executions = log
            .lines()
            .filter_map(|l| l.strip_prefix("stat::number_of_executed_units:"))
            .filter_map(|n| n.trim().parse::<u64>().ok())
            .next_back();
        let result = if output.status.success() {
            "0 crashes".to_string()
        } else {
            failed.push(t.name);
            format!("FAILED (log: {})", log_path.display())
        };
        let executions = executions.map_or_else(|| "?".to_string(), |n| n.to_string());
        println!("| {} | {} | {executions} | {seconds:.0} | {result} |", t.name, t.reads);
    }
    if !failed.is_empty() {
        bail!("fuzz targets failed: {} (crashing inputs are in fuzz/artifacts/)", failed.join(", "));
    }
    Ok(())
}

/// Write a target's seeds into its corpus directory (file names are stable, so seeding twice changes nothing).
fn seed(target: &str, root: &Path, corpus: &Path) -> anyhow::Result<()> {
    let fixtures = root.join("fixtures");
    let copy = |files: &[PathBuf], prefix: Option<u8>| -> anyhow::Result<()> {
        for (i, file) in files.iter().enumerate() {
            let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
            put(corpus, &format!("seed-{}-{i}", prefix.unwrap_or(0)), prefix, &bytes)?;
        }
        Ok(())
    };
    let tiny = fixtures.join("tiny");
    let world = fixtures.join("world");
    let files = |dir: &Path, names: &[&str]| names.iter().map(|n| dir.join(n)).collect::<Vec<_>>();
    let connectivity = || {
        let mut f = files(&tiny.join("connectivity"), &["tinyhouse01_connectivity.json"]);
        f.extend(files(
            &world.join("connectivity"),
            &["1fBpuN14k80_connectivity.json", "MqB82Z63fwR_connectivity.json"],
        ));
        f
    };
    match target {
        "connectivity" | "connectivity_diff" | "world_records" => copy(&connectivity(), None)?,
        "r2r" => {
            let mut f = files(&tiny, &["R2R_tiny.json"]);
            f.extend(files(&world.join("r2r"), &["R2R_val_seen.json", "R2R_test.json"]));
            copy(&f, None)?;
        }
        "reverie" => {
            let mut f = files(&tiny, &["REVERIE_tiny.json"]);
            f.extend(files(&world.join("reverie"), &["REVERIE_test.json", "REVERIE_val_seen.json"]));
            copy(&f, None)?;
        }
        "bboxes" => copy(&files(&tiny, &["BBoxes_tiny.json"]), None)?,
        "submission" | "submission_diff" => {
            let f = files(&tiny, &["submission_r2r.json", "submission_r2r_duet.json", "submission_reverie.json"]);
            for p in 0..3 {
                copy(&f, Some(p))?;
            }
        }
        "submission_eval" => {
            copy(&files(&tiny, &["submission_r2r.json", "submission_r2r_duet.json"]), Some(0))?;
            copy(&files(&tiny, &["submission_r2r.json"]), Some(6))?;
            copy(&files(&tiny, &["submission_reverie.json"]), Some(1))?;
            copy(&files(&tiny, &["submission_reverie.json"]), Some(3))?;
        }
        "house" => copy(&files(&world.join("houses"), &["1fBpuN14k80.json", "MqB82Z63fwR.json"]), None)?,
        "vocab" => copy(&[fixtures.join("vocab.txt"), root.join("sali-policy/tests/data/vocab.txt")], None)?,
        "config" => {
            let json = serde_json::to_vec_pretty(&sali_policy::Config::tiny())?;
            put(corpus, "seed-tiny", None, &json)?;
        }
        "weights" => {
            let tensors = sali_policy::fuzzing::tiny_model_tensors()?;
            let path = corpus.join("seed-tiny-model");
            candle_core::safetensors::save(&tensors, &path).with_context(|| format!("writing {}", path.display()))?;
        }
        "png" | "panorama" => {
            let tmp = std::env::temp_dir().join(format!("sali-fuzz-seed-{}", std::process::id()));
            let frame = sali_env::Frame {
                height: 4,
                width: 8,
                rgb: (0..96).map(|i| (i * 7 % 251) as u8).collect(),
                depth: (0..32).map(|i| 0.25 * i as f32).collect(),
                semantic: (0..32).map(|i| (i % 41) as u8).collect(),
                instance: (0..32).collect(),
            };
            sali_env::write_panorama_pngs(&frame, &tmp, "s", "v")?;
            for (k, kind) in ["rgb", "depth", "semantic", "instance"].into_iter().enumerate() {
                let bytes = std::fs::read(tmp.join("s").join(format!("v_{kind}.png")))?;
                let prefix = (target == "panorama").then_some(k as u8);
                put(corpus, &format!("seed-{kind}"), prefix, &bytes)?;
            }
            std::fs::remove_dir_all(&tmp).ok();
        }
        "features" => sali_policy::fuzzing::tiny_feature_file(&corpus.join("seed-tiny"))?,
        "imagine_weights" => sali_imagine::fuzzing::write_tiny_models(&corpus.join("seed-tiny-models"))?,
        "checkpoint" => {}
        other => bail!("no seeds for {other}"),
    }
    // Committed seeds and every input that ever crashed this target.
    for dir in [root.join("fuzz/seeds").join(target), root.join("fuzz/regressions").join(target)] {
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for entry in entries {
                let path = entry?.path();
                let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                std::fs::copy(&path, corpus.join(&name)).with_context(|| format!("copying {}", path.display()))?;
            }
        }
    }
    Ok(())
}

fn put(corpus: &Path, name: &str, prefix: Option<u8>, bytes: &[u8]) -> anyhow::Result<()> {
    let mut data = Vec::with_capacity(bytes.len() + 1);
    data.extend(prefix);
    data.extend_from_slice(bytes);
    let path = corpus.join(name);
    std::fs::write(&path, data).with_context(|| format!("writing {}", path.display()))
}
