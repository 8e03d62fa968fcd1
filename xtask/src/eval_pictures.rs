//! The eval run's pictures: an episode's memory map (visited, navigable and imagined nodes over the house's rooms),
//! γ_t over the first episodes, and one step's imagined panoramas beside the real ones with the waypoint heatmap.

use std::path::{Path, PathBuf};

use anyhow::Context;
use image::ImageEncoder;
use plotters::prelude::*;
use sali_agent::{EpisodeResult, StepRecord, real_frame};
use sali_env::{House, ObservationSource, WorldData};
use sali_graph::{MemorySnapshot, NodeKind};
use sali_imagine::{ImaginationTree, NmsConfig};
use sali_projector::PanoFrame;

use crate::imagination::ImaginationKit;

/// What the pictures are drawn from.
pub struct PictureInputs<'a> {
    pub out: &'a Path,
    pub world: &'a Path,
    pub data: &'a WorldData,
    pub results: &'a [EpisodeResult],
    pub source: &'a dyn ObservationSource,
    /// The imagination of the run (`None`: reality only, no imagination pictures).
    pub imagination: Option<(&'a ImaginationKit, &'a ImaginationTree)>,
}

const MAP_SIZE: (u32, u32) = (900, 700);
const GAMMA_SIZE: (u32, u32) = (900, 420);

/// Write every picture that applies; the files written.
pub fn write(p: &PictureInputs<'_>) -> anyhow::Result<Vec<PathBuf>> {
    let dir = p.out.join("pictures");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let labels = sali_train::font_available();
    let mut written = Vec::new();
    if let Some(r) = p.results.first()
        && let Some((step, snapshot)) = richest_step(r)
    {
        let house = House::load(&p.world.join("houses").join(format!("{}.json", r.scan)))?;
        let path = dir.join("memory_map.png");
        memory_map(&path, &house, r, step, snapshot, labels)?;
        written.push(path);
    }
    if p.results.iter().any(|r| r.record.steps.iter().any(|s| s.gamma.is_some())) {
        let path = dir.join("gamma.png");
        gamma_plot(&path, p.results, labels)?;
        written.push(path);
    }
    if let Some((kit, tree)) = p.imagination {
        written.extend(imagined_vs_real(&dir, p, kit, tree)?);
    }
    Ok(written)
}

/// The step whose memory held the most imagination (latest on ties), with its snapshot.
fn richest_step(r: &EpisodeResult) -> Option<(&StepRecord, &MemorySnapshot)> {
    r.record
        .steps
        .iter()
        .filter_map(|s| s.memory.as_ref().map(|m| (s, m)))
        .max_by_key(|(s, m)| (m.imagined.len() + s.imagined.merged, s.t))
}

fn png(path: &Path, buf: &[u8], size: (u32, u32)) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes).write_image(buf, size.0, size.1, image::ExtendedColorType::Rgb8)?;
    crate::output::write(path, &bytes)
}

fn plot_err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e}")
}

/// Rooms (grey outlines), the episode's trajectory so far, and the memory's nodes at `step`: visited (blue),
/// current (red), navigable (green; ringed orange when an imagined panorama merged into it), imagined (orange,
/// with the edge to its parent).
fn memory_map(
    path: &Path,
    house: &House,
    r: &EpisodeResult,
    step: &StepRecord,
    m: &MemorySnapshot,
    labels: bool,
) -> anyhow::Result<()> {
    let mut buf = vec![255u8; (MAP_SIZE.0 * MAP_SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, MAP_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let b = &house.bounds;
        let pad = 0.5;
        let mut chart = ChartBuilder::on(&root);
        chart.margin(12);
        if labels {
            chart.caption(
                format!(
                    "{} {}, step {}: {} imagined (triangles), {} navigable merged (ringed); visited blue, current red, \
                     navigable green",
                    r.instr_id,
                    r.scan,
                    step.t,
                    m.imagined.len(),
                    step.imagined.merged
                ),
                ("sans-serif", 14),
            );
            chart.x_label_area_size(30).y_label_area_size(40);
        }
        let mut chart = chart
            .build_cartesian_2d((b.min[0] - pad)..(b.max[0] + pad), (b.min[1] - pad)..(b.max[1] + pad))
            .map_err(plot_err)?;
        if labels {
            chart.configure_mesh().disable_mesh().x_desc("x (m)").y_desc("y (m)").draw().map_err(plot_err)?;
        }
        let grey = RGBColor(190, 190, 190);
        for room in &house.rooms {
            let (lo, hi) = (room.rect.min, room.rect.max);
            chart
                .draw_series(std::iter::once(Rectangle::new([(lo[0], lo[1]), (hi[0], hi[1])], grey.stroke_width(1))))
                .map_err(plot_err)?;
        }
        let at = |vp: &str| m.nodes.iter().find(|n| n.viewpoint == vp).map(|n| (n.location[0], n.location[1]));
        let light = RGBColor(200, 215, 235);
        for e in &m.edges {
            if let (Some(a), Some(c)) = (at(&e.a), at(&e.b)) {
                chart
                    .draw_series(std::iter::once(PathElement::new(vec![a, c], light.stroke_width(1))))
                    .map_err(plot_err)?;
            }
        }
        // The trajectory up to this step.
        let walked: Vec<(f64, f64)> = r.record.legs.iter().take(step.t + 1).flatten().filter_map(|vp| at(vp)).collect();
        chart.draw_series(std::iter::once(PathElement::new(walked, BLUE.stroke_width(2)))).map_err(plot_err)?;
        let orange = RGBColor(240, 140, 20);
        for n in &m.imagined {
            let p = (n.location[0], n.location[1]);
            if let Some(parent) = at(&n.parent).or_else(|| {
                m.imagined
                    .iter()
                    .find(|o| format!("imagined:{}", o.id) == n.parent)
                    .map(|o| (o.location[0], o.location[1]))
            }) {
                chart
                    .draw_series(std::iter::once(PathElement::new(vec![parent, p], orange.stroke_width(1))))
                    .map_err(plot_err)?;
            }
            chart.draw_series(std::iter::once(TriangleMarker::new(p, 7, orange.filled()))).map_err(plot_err)?;
        }
        for n in &m.nodes {
            let p = (n.location[0], n.location[1]);
            let colour = match n.kind {
                NodeKind::Current => RED,
                NodeKind::Visited => BLUE,
                _ => RGBColor(40, 160, 60),
            };
            if n.imagined_merges > 0 {
                chart.draw_series(std::iter::once(Circle::new(p, 9, orange.stroke_width(2)))).map_err(plot_err)?;
            }
            chart.draw_series(std::iter::once(Circle::new(p, 5, colour.filled()))).map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    png(path, &buf, MAP_SIZE)
}

/// γ_t per step for the first episodes that imagined.
fn gamma_plot(path: &Path, results: &[EpisodeResult], labels: bool) -> anyhow::Result<()> {
    let series: Vec<(&str, Vec<(f64, f64)>)> = results
        .iter()
        .map(|r| {
            let pts = r.record.steps.iter().filter_map(|s| s.gamma.map(|g| (s.t as f64, f64::from(g)))).collect();
            (r.instr_id.as_str(), pts)
        })
        .filter(|(_, pts): &(&str, Vec<(f64, f64)>)| !pts.is_empty())
        .take(6)
        .collect();
    let max_t = series.iter().flat_map(|(_, p)| p.iter().map(|q| q.0)).fold(1.0, f64::max);
    let mut buf = vec![255u8; (GAMMA_SIZE.0 * GAMMA_SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, GAMMA_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root);
        chart.margin(12);
        if labels {
            chart.caption("γ_t over the episode (dynamic fusion weight of imagined scores)", ("sans-serif", 18));
            chart.x_label_area_size(30).y_label_area_size(40);
        }
        let mut chart = chart.build_cartesian_2d(0.0..max_t, 0.0..1.0).map_err(plot_err)?;
        if labels {
            chart.configure_mesh().x_desc("step t").y_desc("γ_t").draw().map_err(plot_err)?;
        }
        for (k, (name, pts)) in series.iter().enumerate() {
            let colour = Palette99::pick(k).to_rgba();
            let s =
                chart.draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2))).map_err(plot_err)?;
            if labels {
                s.label(*name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour));
            }
        }
        if labels {
            chart.configure_series_labels().background_style(WHITE.mix(0.8)).draw().map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    png(path, &buf, GAMMA_SIZE)
}

/// The first episode's second step (its history holds K real frames): the panoramas the tree imagined at the
/// unvisited neighbours beside the real ones there, with the waypoint heatmap — the same tree, history and seed as
/// in the run, so the same panoramas.
fn imagined_vs_real(
    dir: &Path,
    p: &PictureInputs<'_>,
    kit: &ImaginationKit,
    tree: &ImaginationTree,
) -> anyhow::Result<Vec<PathBuf>> {
    let Some(r) = p.results.first() else { return Ok(Vec::new()) };
    let k = tree.config().history;
    if r.record.steps.is_empty() {
        return Ok(Vec::new());
    }
    let t = usize::from(r.record.steps.len() > 1);
    let step = &r.record.steps[t];
    let first = (t + 1).saturating_sub(k);
    let mut history: Vec<PanoFrame> = Vec::new();
    for s in &r.record.steps[first..=t] {
        let frame = p.source.panorama(&r.scan, &s.viewpoint)?;
        history.push(real_frame(&frame, p.data.position(&r.scan, &s.viewpoint)?)?);
    }
    // Unvisited neighbours at this step: candidates not visited before it.
    let visited: std::collections::BTreeSet<&str> = r.record.steps[..=t].iter().map(|s| s.viewpoint.as_str()).collect();
    let neighbours: Vec<&String> = step.candidates.iter().filter(|c| !visited.contains(c.as_str())).collect();
    let positions = neighbours
        .iter()
        .map(|vp| p.data.position(&r.scan, vp).map(|q| nalgebra::Point3::new(q[0], q[1], q[2])))
        .collect::<Result<Vec<_>, _>>()?;
    let nodes = tree.imagine(&history, &positions)?;
    let nms = match tree.config().waypoints {
        sali_imagine::WaypointSource::Model(nms) => nms,
        sali_imagine::WaypointSource::Random { .. } => NmsConfig::default(),
    };
    let mut written = Vec::new();
    for node in nodes.iter().filter(|n| n.step == 1).take(3) {
        let Some(j) = node.neighbour else { continue };
        let vp = neighbours[j];
        let truth = p.source.panorama(&r.scan, vp)?;
        let meta = sali_train::ExampleMeta {
            sample: 0,
            scan: r.scan.clone(),
            path_id: r.instr_id.split('_').next().and_then(|s| s.parse().ok()).unwrap_or(0),
            viewpoints: [step.viewpoint.clone(), vp.clone()],
            step: 1,
        };
        let example = sali_train::example_for(&kit.weights.waypoint, &nms, meta, &history, node, &truth)?;
        let path = dir.join(format!("imagined_vs_real_step{t}_{vp}.png"));
        let img = crate::imagine_quality::picture(&example);
        let mut bytes = Vec::new();
        image::codecs::png::PngEncoder::new(&mut bytes).write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )?;
        crate::output::write(&path, &bytes)?;
        written.push(path);
    }
    Ok(written)
}
