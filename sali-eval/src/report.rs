//! Human and machine output of a [`Report`]: the results table, the JSON summary and the per-subset breakdown.

use serde::Serialize;

use crate::annotations::{Annotations, Task};
use crate::metrics::{ItemScore, Protocol, Report, Summary, summarize};
use crate::subsets::{Subset, classify};

/// Means over the items of one instruction subset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubsetSummary {
    /// The subset.
    pub subset: Subset,
    /// Its means; `None` when no scored instruction falls in it.
    pub summary: Option<Summary>,
}

/// Per-subset means of `report`, classifying each item by its instruction text.
pub fn subset_summaries(report: &Report, annotations: &Annotations) -> Vec<SubsetSummary> {
    let memberships: Vec<Vec<Subset>> = report
        .items
        .iter()
        .map(|item| annotations.get(&item.instr_id).map(|ins| classify(&ins.text)).unwrap_or_default())
        .collect();
    Subset::ALL
        .into_iter()
        .map(|subset| {
            let items: Vec<ItemScore> = report
                .items
                .iter()
                .zip(&memberships)
                .filter(|(_, m)| m.contains(&subset))
                .map(|(item, _)| item.clone())
                .collect();
            let summary = (!items.is_empty()).then(|| summarize(report.task, report.protocol, &items));
            SubsetSummary { subset, summary }
        })
        .collect()
}

/// The JSON object `sali-eval --json` prints: `n`, the metrics (rates as fractions) and, if asked, the subsets.
#[derive(Debug, Serialize)]
pub struct JsonOutput<'a> {
    /// Task.
    pub task: Task,
    /// Protocol.
    pub protocol: Protocol,
    /// The means, flattened into the object.
    #[serde(flatten)]
    pub summary: &'a Summary,
    /// Number of warnings (duplicates, extra or missing ids).
    pub warnings: usize,
    /// Per-subset means.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub subsets: Option<Vec<SubsetSummary>>,
}

fn header(task: Task) -> Vec<&'static str> {
    let mut h = vec!["TL", "NE", "OSR", "SR", "SPL", "nDTW", "SDTW", "CLS"];
    if task == Task::Reverie {
        h.extend(["RGS", "RGSPL"]);
    }
    h
}

fn cells(task: Task, s: &Summary) -> Vec<String> {
    let pct = |x: f64| format!("{:.2}", 100.0 * x);
    let mut c = vec![
        format!("{:.2}", s.tl),
        format!("{:.2}", s.ne),
        pct(s.osr),
        pct(s.sr),
        pct(s.spl),
        pct(s.ndtw),
        pct(s.sdtw),
        pct(s.cls),
    ];
    if task == Task::Reverie {
        c.push(pct(s.rgs.unwrap_or(f64::NAN)));
        c.push(pct(s.rgspl.unwrap_or(f64::NAN)));
    }
    c
}

/// A markdown results table: lengths in metres, rates in percent with 2 decimals (as DUET and the papers print them).
/// With `subsets`, one row per subset follows the row of all items.
pub fn results_table(report: &Report, label: &str, subsets: Option<&[SubsetSummary]>) -> String {
    let head = header(report.task);
    let mut out = String::new();
    out.push_str(&format!("| {label} | n | {} |\n", head.join(" | ")));
    out.push_str(&format!("|---|---:|{}\n", "---:|".repeat(head.len())));
    let row = |name: &str, s: &Summary| format!("| {name} | {} | {} |\n", s.n, cells(report.task, s).join(" | "));
    out.push_str(&row("all", &report.summary));
    for sub in subsets.unwrap_or_default() {
        let name = format!("{} {}", sub.subset, sub.subset.describe());
        match &sub.summary {
            Some(s) => out.push_str(&row(&name, s)),
            None => out.push_str(&format!("| {name} | 0 |{}\n", " - |".repeat(head.len()))),
        }
    }
    out
}
