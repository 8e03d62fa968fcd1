//! Wall time of one R2R evaluation from the files on disk to the summary (what `cargo xtask bench eval` times), and
//! of its phases run one after the other: annotations, connectivity of their scans, the submission, scoring.
//!
//! `cargo run --release -p sali-eval --example eval_timing -- CONNECTIVITY_DIR ANNOTATIONS SUBMISSION [RUNS]`

use std::path::PathBuf;
use std::time::Instant;

use sali_eval::{
    Annotations, Connectivity, EvalConfig, EvalFiles, EvalInputs, Evaluator, Protocol, Submission, SubmissionFormat,
    Task,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [conn, ann, sub, rest @ ..] = args.as_slice() else {
        return Err("usage: eval_timing CONNECTIVITY_DIR ANNOTATIONS SUBMISSION [RUNS]".into());
    };
    let runs: usize = rest.first().map_or(Ok(20), |r| r.parse())?;
    let (conn, ann, sub) = (PathBuf::from(conn), PathBuf::from(ann), PathBuf::from(sub));
    let config = EvalConfig { protocol: Protocol::Official, allow_jumps: false };
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let (mut total, mut phases) = (Vec::new(), vec![Vec::new(); 4]);
    for _ in 0..runs {
        let t = Instant::now();
        let files = EvalFiles {
            task: Task::R2r,
            connectivity: conn.clone(),
            annotations: vec![ann.clone()],
            submission: sub.clone(),
            format: SubmissionFormat::Auto,
            bboxes: None,
        };
        let report = EvalInputs::load(&files)?.evaluate(&config)?;
        total.push(ms(t));
        assert!(report.summary.n > 0);

        let t = Instant::now();
        let annotations = Annotations::load_r2r(&[ann.as_path()])?;
        phases[0].push(ms(t));
        let t = Instant::now();
        let connectivity = Connectivity::load(&conn, &annotations.scans())?;
        phases[1].push(ms(t));
        let t = Instant::now();
        let submission = Submission::load(&sub, SubmissionFormat::Auto)?;
        phases[2].push(ms(t));
        let t = Instant::now();
        Evaluator::new(&connectivity, &annotations, None).evaluate(&submission, &config)?;
        phases[3].push(ms(t));
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[0], v[v.len() / 2])
    };
    let (min, median) = stats(&mut total);
    println!(
        "whole evaluation (phases in parallel where they can): min {min:.2} ms, median {median:.2} ms, {runs} runs"
    );
    for (name, v) in ["annotations", "connectivity", "submission", "scoring"].iter().zip(&mut phases) {
        let (min, median) = stats(v);
        println!("  {name:<13} min {min:.2} ms, median {median:.2} ms");
    }
    Ok(())
}
